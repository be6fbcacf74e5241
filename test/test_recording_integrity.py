"""No file destroys data or exhausts memory (issue 28): commands never write onto their
inputs, chunks are decompressed within a cap whatever they claim, unreadable paths are
named for what they are. Every command runs as a real ``cm_sim`` child process."""
import os
import shutil
import tempfile

import pytest
import zstandard

from bag_bombs import TOPIC, first_chunk, good_bag, make_bomb, run_measured
from conftest import executable
from recording.errors import DEFAULT_MAX_CHUNK_MB
from recording.reader import BagReader
from recording.writer import BagWriter

BOUND_MB = 512              # README: every bag command's peak memory with the default cap
SAMPLE = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'bags',
                      'sample_gearbox_crack.mcap')


def cm_sim(*args, env=None):
    return run_measured([executable('cm_sim')] + [str(a) for a in args], env=env)


def one_line_error(rc, err, *words):
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, (rc, err)
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope='module')
def bombs():
    folder = tempfile.mkdtemp(prefix='cm_bomb_')
    made = {key: make_bomb(folder, *key) for key in
            [('unfinished', 'zstd'), ('cut', 'zstd'), ('indexed', 'zstd'),
             ('unfinished', 'lz4')]}
    yield made
    shutil.rmtree(folder, ignore_errors=True)


def test_the_bombs_are_what_they_claim(bombs):
    for path in bombs.values():
        assert os.path.getsize(path) < 8 * 1024 * 1024
    with open(bombs[('indexed', 'zstd')], 'rb') as f:
        blob = f.read()
    _, _, payload, _, _ = first_chunk(blob)
    reader = zstandard.ZstdDecompressor().stream_reader(payload, read_across_frames=True)
    expanded = 0
    while expanded <= BOUND_MB << 20:   # expands past the bound (read in pieces here too)
        piece = len(reader.read(1 << 24))
        assert piece
        expanded += piece


@pytest.mark.parametrize('layout, codec, command', [
    ('unfinished', 'zstd', 'info'), ('unfinished', 'zstd', 'export'),
    ('unfinished', 'zstd', 'recover'), ('unfinished', 'zstd', 'analyze'),
    ('cut', 'zstd', 'info'), ('cut', 'zstd', 'recover'),
    ('indexed', 'zstd', 'export'), ('indexed', 'zstd', 'analyze'),
    ('unfinished', 'lz4', 'export')])
def test_a_decompression_bomb_is_refused_within_the_memory_bound(bombs, tmp_path, layout,
                                                                 codec, command):
    path = bombs[(layout, codec)]
    args = {'info': ['bag', 'info', path],
            'export': ['bag', 'export', path, '--topic', TOPIC, '--csv', tmp_path / 'x.csv'],
            'recover': ['bag', 'recover', path, '-o', tmp_path / 'r.mcap'],
            'analyze': ['analyze', path]}[command]
    rc, _, err, peak_mb = cm_sim(*args)
    line = one_line_error(rc, err, 'per-chunk cap', f'{DEFAULT_MAX_CHUNK_MB:g} MiB',
                          'CM_SIM_BAG_MAX_CHUNK_MB')
    assert 'at byte ' in line
    assert peak_mb < BOUND_MB, (peak_mb, line)
    assert not os.path.exists(tmp_path / 'r.mcap')


def test_an_indexed_bomb_still_has_its_info_from_the_summary(bombs):
    rc, out, err, peak_mb = cm_sim('bag', 'info', bombs[('indexed', 'zstd')])
    assert rc == 0, err
    assert f'Topic: {TOPIC}' in out and peak_mb < BOUND_MB


def test_the_cap_is_an_option_and_an_environment_variable(tmp_path):
    bag = tmp_path / 'big.mcap'
    good_bag(str(bag), values=100000)   # one ~0.8 MB chunk
    out = tmp_path / 'x.csv'
    rc, _, err, _ = cm_sim('bag', 'export', bag, '--topic', TOPIC, '--csv', out,
                           '--max-chunk-mb', '0.25')
    one_line_error(rc, err, 'per-chunk cap of 0.25 MiB')
    env = dict(os.environ, CM_SIM_BAG_MAX_CHUNK_MB='0.25')
    rc, _, err, _ = cm_sim('analyze', bag, env=env)
    one_line_error(rc, err, 'per-chunk cap of 0.25 MiB')
    env['CM_SIM_BAG_MAX_CHUNK_MB'] = 'lots'
    rc, _, err, _ = cm_sim('bag', 'info', bag, env=env)
    one_line_error(rc, err, 'CM_SIM_BAG_MAX_CHUNK_MB', 'positive number')
    rc, _, err, _ = cm_sim('bag', 'export', bag, '--topic', TOPIC, '--csv', out,
                           '--max-chunk-mb', '2')
    assert rc == 0, err
    with BagReader(str(bag), max_chunk_mb=2) as r:
        assert [m.topic for m in r.messages()] == [TOPIC]


# ----------------------------------------------------------------------------- outputs

@pytest.fixture
def bag_links(tmp_path):
    """An unfinished copy of the sample bag (recover would write), a symlink and a hard
    link to it; returns (bag, symlink, hard link, the bag's bytes)."""
    bag = tmp_path / 'B.mcap'
    with open(SAMPLE, 'rb') as f:
        data = f.read()
    data = data[:len(data) - 1000]   # the writer was "killed": recover has work to do
    bag.write_bytes(data)
    (tmp_path / 'L.mcap').symlink_to('B.mcap')
    os.link(bag, tmp_path / 'H.mcap')
    return bag, tmp_path / 'L.mcap', tmp_path / 'H.mcap', data


def _outputs(bag, link, hard):
    """(input, output) pairs naming one file: the same path, another spelling of it, a
    symlink and a hard link, each way round."""
    return [(bag, bag), (bag, os.path.join(os.path.dirname(bag), '.', 'B.mcap')),
            (bag, link), (link, bag), (bag, hard)]


def test_export_never_writes_onto_its_input(bag_links):
    bag, link, hard, data = bag_links
    for inp, out in _outputs(bag, link, hard):
        rc, _, err, _ = cm_sim('bag', 'export', inp, '--topic', TOPIC, '--csv', out)
        one_line_error(rc, err, f'output {out} is the input', 'nothing written')
        assert bag.read_bytes() == data


def test_recover_never_writes_onto_its_input(bag_links):
    bag, link, hard, data = bag_links
    for inp, out in _outputs(bag, link, hard)[2:]:
        rc, _, err, _ = cm_sim('bag', 'recover', inp, '-o', out)
        one_line_error(rc, err, f'output {out} is the input')
        assert bag.read_bytes() == data
    rc, out, err, _ = cm_sim('bag', 'recover', link)   # a real copy still works
    assert rc == 0 and 'recovered' in out, err
    assert bag.read_bytes() == data


def test_a_bag_folder_file_is_an_input_too(tmp_path):
    folder = tmp_path / 'bagdir'
    folder.mkdir()
    shutil.copyfile(SAMPLE, folder / 'bagdir_0.mcap')
    before = (folder / 'bagdir_0.mcap').read_bytes()
    rc, _, err, _ = cm_sim('bag', 'export', folder, '--topic', TOPIC, '--csv',
                           folder / 'bagdir_0.mcap')
    one_line_error(rc, err, 'is the input')
    assert (folder / 'bagdir_0.mcap').read_bytes() == before


def test_report_and_fleet_analyze_never_write_onto_their_inputs(bag_links):
    bag, link, hard, data = bag_links
    for args in (['report', link, '--output', bag],
                 ['fleet-analyze', bag, '--workers', '0', '--json', hard],
                 ['fleet-analyze', bag, '--workers', '0', '--image', link]):
        rc, _, err, _ = cm_sim(*args)
        one_line_error(rc, err, 'is the input')
        assert bag.read_bytes() == data


def test_run_refuses_a_summary_onto_its_scenario_before_running(tmp_path):
    from condition_monitoring_sim.scenario import scenario_path
    scenario = tmp_path / 'healthy.yaml'
    shutil.copyfile(scenario_path('healthy'), scenario)
    before = scenario.read_bytes()
    os.link(scenario, tmp_path / 'same.json')
    rc, _, err, _ = cm_sim('run', scenario, '--json', tmp_path / 'same.json')
    one_line_error(rc, err, 'is the input')
    assert scenario.read_bytes() == before


# ----------------------------------------------------------------------------- paths

def test_a_symlink_loop_is_named_as_one(tmp_path):
    (tmp_path / 'a.mcap').symlink_to('b.mcap')
    (tmp_path / 'b.mcap').symlink_to('a.mcap')
    (tmp_path / 'gone.mcap').symlink_to('nowhere.mcap')
    loop = tmp_path / 'a.mcap'
    for args in (['bag', 'info', loop], ['report', loop], ['fleet-analyze', loop]):
        rc, _, err, _ = cm_sim(*args)
        line = one_line_error(rc, err, 'symlink loop')
        assert 'no such file' not in line
    rc, _, err, _ = cm_sim('bag', 'info', tmp_path / 'gone.mcap')
    one_line_error(rc, err, 'symlink to nowhere.mcap, which does not exist')
    rc, _, err, _ = cm_sim('bag', 'export', SAMPLE, '--topic', TOPIC, '--csv', loop)
    one_line_error(rc, err, 'output', 'symlink loop')


def test_path_problem_and_check_output_name_each_case(tmp_path):
    from cm_base.paths import PathError, check_output, path_problem
    good = tmp_path / 'good.txt'
    good.write_text('x')
    os.mkfifo(tmp_path / 'fifo')
    (tmp_path / 'loop').symlink_to('loop')
    assert path_problem(str(good)) == '' and path_problem(str(tmp_path)) == ''
    assert 'FIFO' in path_problem(str(tmp_path / 'fifo'))   # refused, never opened (no hang)
    assert 'symlink loop' in path_problem(str(tmp_path / 'loop'))
    assert 'not a directory' in path_problem(str(good / 'inside'))
    assert 'no such file' in path_problem(str(tmp_path / 'absent'))
    check_output(str(tmp_path / 'new.csv'), [str(good)])   # a new file is never an input
    check_output('-', [str(good)])
    check_output(str(tmp_path / 'other.txt'), [str(good), str(tmp_path / 'absent')])
    with pytest.raises(PathError, match='is the input'):
        check_output(str(good), [str(tmp_path / 'absent'), str(good)])
    with pytest.raises(PathError, match='symlink loop'):
        check_output(str(tmp_path / 'loop'), [str(good)])
    assert good.read_text() == 'x'


def test_chunks_overlapping_in_log_time_cannot_hold_more_than_the_cap(tmp_path):
    """Each chunk is under the cap, but all share one log time: ordering them would hold
    every message at once. Refused within the bound; the summary alone still reads."""
    bag = tmp_path / 'overlap.mcap'
    w = BagWriter(str(bag), chunk_size=40 << 20, compression='zstd')
    w.add_topic(TOPIC, 'std_msgs/msg/Float64MultiArray')
    for _ in range(12 * 10):   # 12 chunks of 10 messages of 4 MiB zeros, ~20 kB on disk
        w.write(TOPIC, b'\0' * (4 << 20), 10 ** 18)
    w.close()
    assert os.path.getsize(bag) < 1 << 20
    rc, _, err, peak_mb = cm_sim('bag', 'export', bag, '--topic', TOPIC, '--csv',
                                 tmp_path / 'x.csv')
    one_line_error(rc, err, 'overlap in log time', 'per-chunk cap')
    assert peak_mb < BOUND_MB, peak_mb
    rc, out, err, _ = cm_sim('bag', 'info', bag)
    assert rc == 0 and "Messages:          120" in out, err
