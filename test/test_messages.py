"""The shared labelled-table helper: round trips and one-line errors for bad layouts."""
import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from cm_base.messages import (LayoutError, level_name, make_status,
                              msg_to_scalars, msg_to_table, scalars_to_msg,
                              seconds_to_time, table_to_msg, time_to_seconds)


def test_table_round_trip_keeps_values_and_labels():
    arr = np.arange(12.0).reshape(4, 3) / 7.0
    msg = table_to_msg(arr, ['time', 'sun', 'carrier'])
    assert msg.layout.dim[0].label == 'samples' and msg.layout.dim[0].size == 4
    assert msg.layout.dim[1].label == 'time,sun,carrier' and msg.layout.dim[1].size == 3
    back, cols = msg_to_table(msg, require=['sun'])
    assert cols == ['time', 'sun', 'carrier']
    np.testing.assert_array_equal(back, arr)


def test_scalars_round_trip():
    values = {'time': 1.5, 'mean_density': 1800.25}
    assert msg_to_scalars(scalars_to_msg(values)) == values


@pytest.mark.parametrize('mutate, words', [
    (lambda m: m.layout.dim.pop(), 'expected 2 layout dims'),
    (lambda m: setattr(m.layout.dim[1], 'label', 'a,b'), 'column labels'),
    (lambda m: setattr(m.layout.dim[1], 'label', 'a,a,b'), 'duplicate'),
    (lambda m: setattr(m, 'data', [1.0, 2.0]), 'data length'),
])
def test_malformed_layout_raises_layout_error(mutate, words):
    msg = table_to_msg(np.zeros((2, 3)), ['a', 'b', 'c'])
    mutate(msg)
    with pytest.raises(LayoutError, match=words):
        msg_to_table(msg)


def test_missing_required_column_and_empty():
    msg = table_to_msg(np.zeros((2, 2)), ['time', 'sun'])
    with pytest.raises(LayoutError, match='missing column'):
        msg_to_table(msg, require=['carrier'])
    empty = Float64MultiArray()
    empty.layout.dim = [MultiArrayDimension(label='samples', size=0, stride=0),
                        MultiArrayDimension(label='time', size=1, stride=1)]
    with pytest.raises(LayoutError, match='empty'):
        msg_to_table(empty)


def test_time_conversion_and_status():
    t = seconds_to_time(1797164131.999999999)
    assert abs(time_to_seconds(t) - 1797164132.0) < 1e-6 and t.nanosec < 1_000_000_000
    st = make_status('gb: modal tracking', 'gb1', 'WARN', 'shift', {'mode_1_hz': 151.23456789})
    assert level_name(st.level) == 'WARN'
    assert float(st.values[0].value) == 151.23456789   # exact: read back as the same float
