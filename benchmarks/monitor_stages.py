"""The stages of one ModalMonitor whose CPU the benchmarks report (bench_diagnostics
table 11, bench_monitor_compare): each stage is a method of the monitor or of one of its
parts, timed through the instance (this thread's CPU). Imports nothing of the project,
so a benchmark can time a monitor of another checkout too."""
import time

# (label, the monitor's attribute holding the part or None for the monitor, methods)
CPU_STAGES = (('cross-spectra', 'acc', ('add',)),
              ('mode fits', None, ('_identify',)),
              ('sensor health', 'health', ('add',)),
              ('band survey', 'survey', ('add',)),
              ('survey coverage', None, ('coverage_gaps',)),
              ('harmonic test', 'harmonics', ('feed', 'recognise')))


def timed(obj, name, spent, label):
    """Make ``obj.name`` (a method its owner calls through the instance) add the CPU
    seconds of this thread it takes to ``spent[label]``."""
    f = getattr(obj, name)

    def wrapper(*args, **kwargs):
        t0 = time.thread_time()
        try:
            return f(*args, **kwargs)
        finally:
            spent[label] += time.thread_time() - t0
    setattr(obj, name, wrapper)


def time_stages(mon, spent):
    """Time every CPU_STAGES stage ``mon`` has into ``spent`` (label -> s); returns the
    labels timed (a monitor of an older checkout lacks some stages)."""
    labels = []
    for label, owner, names in CPU_STAGES:
        part = mon if owner is None else getattr(mon, owner, None)
        if part is None or not all(callable(getattr(part, n, None)) for n in names):
            continue
        for name in names:
            timed(part, name, spent, label)
        labels.append(label)
    return labels
