"""The report image of a recording: what a condition-monitoring engineer looks at first.

Its panels are the node plugins' (NodePlugin.report, a cm_base.plugins.ReportSection: the
diagnostics' modal tracking, FRF and channel health, the compactor's density and
compaction, ...), in plugin order: the half-width panels two to a row, then the wide ones,
each a row of its own. The bag is read once; each plugin's collector takes the messages
of its topics, and each panel says 'no data' when the bag lacks them.
"""
from typing import Any

from cm_base.paths import check_output
from cm_base.plugins import ReportPanel, ReportSection, load_plugins
from recording.reader import BagReader

FIGURE_WIDTH_IN = 13.0
ROW_HEIGHT_IN = 11.0 / 2.45   # a half-width row (a wide row: times its height); the demo's
#                               image, 1 + 1 + 0.45 rows, stays 13 x 11 in


def report_sections() -> dict[str, ReportSection]:
    """executable -> ReportSection of every installed plugin with one, in plugin order."""
    sections = {e: p.load_report() for e, p in load_plugins().items()}
    return {e: s for e, s in sections.items() if s is not None}


def _readers(recorded: list[str], sections: dict[str, ReportSection]) -> dict[str, list]:
    """recorded topic -> [(executable, name as the section lists it, namespace)]."""
    out: dict[str, list] = {}
    for topic in recorded:
        for exe, section in sections.items():
            for name in section.topics:
                if name == topic or (not name.startswith('/') and topic.endswith('/' + name)):
                    out.setdefault(topic, []).append((exe, name, topic[:len(topic) - len(name)]))
    return out


def load_series(bag_path: str, sections: dict[str, ReportSection] | None = None
                ) -> dict[str, Any]:
    """executable -> its section's ``series()`` from the bag (time in s since the bag's
    start); ``sections`` default: report_sections()."""
    sections = report_sections() if sections is None else sections
    collectors = {exe: s.collector() for exe, s in sections.items()}
    with BagReader(bag_path) as reader:
        info = reader.info()
        readers = _readers([t.name for t in info.topics], sections)
        for topic, _type, t_ns, msg in reader.read(list(readers)):
            t_s = (t_ns - info.start_ns) * 1e-9
            for exe, name, namespace in readers[topic]:
                try:
                    collectors[exe].add(name, namespace, t_s, msg)
                except ValueError:   # a malformed message is not worth losing the report over
                    continue
    return {exe: c.series() for exe, c in collectors.items()}


def panel_rows(sections: dict[str, ReportSection]) -> list[list[tuple[str, ReportPanel]]]:
    """The image's rows of (executable, panel): the half-width panels two to a row in
    plugin order, then each wide panel on a row of its own."""
    panels = [(exe, p) for exe, s in sections.items() for p in s.panels]
    half = [x for x in panels if not x[1].wide]
    return [half[i:i + 2] for i in range(0, len(half), 2)] + [[x] for x in panels if x[1].wide]


def draw_report(bag_path: str) -> Any:
    """The report figure of ``bag_path`` (a matplotlib Figure; close it when done)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    sections = report_sections()
    series = load_series(bag_path, sections)
    rows = panel_rows(sections)
    heights = [max(p.height for _, p in row) for row in rows]
    fig = plt.figure(figsize=(FIGURE_WIDTH_IN, ROW_HEIGHT_IN * sum(heights)))
    grid = fig.add_gridspec(len(rows), 2, height_ratios=heights)
    fig.suptitle(f'condition_monitoring_sim report: {bag_path}', fontsize=10)
    for r, row in enumerate(rows):
        for c, (exe, panel) in enumerate(row):
            ax = fig.add_subplot(grid[r, :] if panel.wide else grid[r, c])
            _title(ax, panel.title, panel.draw(fig, ax, series[exe]))
    fig.tight_layout()
    return fig


def make_report(bag_path: str, png_path: str) -> str:
    """Draw the report of ``bag_path`` into ``png_path``; return the path. PathError
    (nothing read or written) when ``png_path`` is the bag or one of its files."""
    check_output(png_path, [bag_path])
    fig = draw_report(bag_path)
    import matplotlib.pyplot as plt
    fig.savefig(png_path, dpi=90)
    plt.close(fig)
    return png_path


def _title(ax: Any, title: str, have: bool) -> None:
    ax.set_title(title, fontsize=10)
    if not have:
        ax.text(0.5, 0.5, 'no data in this recording', ha='center', va='center',
                transform=ax.transAxes, color='0.5')
        ax.set_xticks([])
        ax.set_yticks([])
