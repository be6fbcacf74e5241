"""Helpers shared by the recording tests: compare messages across decoders."""
import dataclasses

import numpy as np


def plain(msg):
    """A message from rclpy or from rosbags as nested dicts/lists of scalars.

    CDR alignment padding is not zeroed by the serializer, so equal messages can
    have different bytes: compare decoded content instead.
    """
    if hasattr(msg, 'get_fields_and_field_types'):
        return {f: plain(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if dataclasses.is_dataclass(msg):
        return {f.name: plain(getattr(msg, f.name)) for f in dataclasses.fields(msg)
                if not f.name.startswith('__') and not f.name.isupper()}  # skip constants
    if isinstance(msg, np.ndarray):
        return [plain(x) for x in msg.tolist()]
    if isinstance(msg, (list, tuple)) or hasattr(msg, 'typecode'):
        return [plain(x) for x in msg]
    if isinstance(msg, (bytes, bytearray)):  # rclpy: a 'byte' field is bytes of length 1
        return msg[0] if len(msg) == 1 else list(msg)
    if isinstance(msg, np.generic):
        return msg.item()
    return msg
