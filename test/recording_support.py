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


# ----------------------------------------------------------------------------- MCAP variants
# The MCAP specification's conformance options, each of which a valid file may or may not
# use. Index options only exist in chunked files. rosbag2 writes files without repeated
# channels/schemas with its noRepeatedChannels / noRepeatedSchemas storage options.
MCAP_OPTIONS = ('chunked', 'chunk_index', 'message_index', 'padding', 'repeat_channels',
                'repeat_schemas', 'statistics', 'summary_offsets')


def mcap_variants():
    """Every valid combination of MCAP_OPTIONS, as dicts (160 of them)."""
    import itertools
    out = []
    for bits in itertools.product((False, True), repeat=len(MCAP_OPTIONS)):
        v = dict(zip(MCAP_OPTIONS, bits))
        if not v['chunked'] and (v['chunk_index'] or v['message_index']):
            continue
        out.append(v)
    return out


def variant_name(v):
    return '-'.join(k for k in MCAP_OPTIONS if v[k]) or 'plain'


# Bytes a reader must skip at the end of a record (the spec lets records grow new fields).
# Not on Messages (their data runs to the record's end), nor the Footer (found at a fixed
# distance from the end of the file), nor inside chunks (the mcap library's chunk parser,
# our oracle, does not skip them there).
PADDING = b'\x00pad\xff'


def _padded_builder_class():
    from mcap.data_stream import RecordBuilder
    from mcap.opcode import Opcode

    class PaddedRecordBuilder(RecordBuilder):
        def start_record(self, opcode):
            self._opcode = opcode
            super().start_record(opcode)

        def finish_record(self):
            if self._opcode not in (Opcode.FOOTER, Opcode.MESSAGE):
                self.write(PADDING)
            super().finish_record()
    return PaddedRecordBuilder


def variant_messages(n=40, shuffled=False, seed=0):
    """(topic, type, cdr bytes, log_time_ns, publish_time_ns, sequence) for a variant file:
    three topics, two sharing a type; log times increasing unless ``shuffled``."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String
    rng = np.random.default_rng(seed)
    t0 = 1_760_000_000 * 10 ** 9
    out = []
    for i in range(n):
        t = t0 + i * 7_000_000 + int(rng.integers(0, 3_000_000))
        arr = Float64MultiArray(data=rng.standard_normal(int(rng.integers(1, 60))).tolist())
        out.append(('/v/vibration', 'std_msgs/msg/Float64MultiArray', serialize_message(arr),
                    t, t - 1000, i))
        if i % 3 == 0:
            out.append(('/v/chatter', 'std_msgs/msg/String',
                        serialize_message(String(data=f'message {i}')), t + 1, t - 5, i))
        if i % 4 == 1:
            js = JointState(name=['sun'], position=[float(i)], velocity=[0.0], effort=[1.0])
            out.append(('/v/other_array', 'std_msgs/msg/Float64MultiArray',
                        serialize_message(Float64MultiArray(data=[float(i)])), t + 2, t, i))
            out.append(('/v/joints', 'sensor_msgs/msg/JointState', serialize_message(js),
                        t + 3, t, i))
    if shuffled:
        order = rng.permutation(len(out))
        out = [out[k] for k in order]
    return out


# a registered topic that never gets a message: info() must still list it
SILENT_TOPIC = ('/v/silent', 'std_msgs/msg/String')


def write_variant(path, v, messages, compression='zstd', chunk_size=1500,
                  message_encoding='cdr', schema_encoding='ros2msg'):
    """Write ``messages`` (variant_messages) with the mcap library's writer, using exactly
    the options ``v`` (a dict of MCAP_OPTIONS) and the rosbag2 layout otherwise."""
    from unittest import mock

    from mcap import writer as mcap_writer
    from mcap.writer import CompressionType, IndexType, Writer

    from recording import typesupport
    index = IndexType.ATTACHMENT | IndexType.METADATA
    if v['chunk_index']:
        index |= IndexType.CHUNK
    if v['message_index']:
        index |= IndexType.MESSAGE
    codec = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
             'none': CompressionType.NONE}[compression]
    padded = _padded_builder_class() if v['padding'] else None
    with open(path, 'wb') as f:
        w = Writer(f, chunk_size=chunk_size, compression=codec, index_types=index,
                   repeat_channels=v['repeat_channels'], repeat_schemas=v['repeat_schemas'],
                   use_chunking=v['chunked'], use_statistics=v['statistics'],
                   use_summary_offsets=v['summary_offsets'])
        if padded is not None:
            w._Writer__record_builder = padded()
        w.start(profile='ros2', library='recording_support variant writer')
        schemas, channels = {}, {}
        topics = [(t, ty) for t, ty, *_ in messages] + [SILENT_TOPIC]
        for topic, type_name in topics:
            if topic in channels:
                continue
            if type_name not in schemas:
                schemas[type_name] = w.register_schema(
                    type_name, schema_encoding,
                    typesupport.message_definition(type_name).encode())
            channels[topic] = w.register_channel(
                topic, message_encoding, schemas[type_name],
                {'offered_qos_profiles': '', 'topic_type_hash': typesupport.type_hash(type_name)})
        w.add_metadata('extra', {'note': 'not a rosbag2 record'})
        for k, (topic, _, data, log_ns, pub_ns, seq) in enumerate(messages):
            w.add_message(channels[topic], log_ns, data, pub_ns, seq)
            if k == len(messages) // 2:
                w.add_attachment(log_ns, log_ns, 'note.txt', 'text/plain', b'attached')
        if padded is not None:
            with mock.patch.object(mcap_writer, 'RecordBuilder', padded):  # summary records
                w.finish()
        else:
            w.finish()
    return path


def oracle_messages(path, validate_crcs=True):
    """(topic, type, log_time, publish_time, sequence, data) in file order, read with the
    mcap library's StreamReader (CRCs checked), and {topic: (type, message encoding)}."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    schemas, channels, out = {}, {}, []
    with open(path, 'rb') as f:
        for r in StreamReader(f, validate_crcs=validate_crcs).records:
            if isinstance(r, Schema):
                schemas[r.id] = r
            elif isinstance(r, Channel):
                channels[r.id] = r
            elif isinstance(r, Message):
                ch = channels[r.channel_id]
                out.append((ch.topic, schemas[ch.schema_id].name, r.log_time, r.publish_time,
                            r.sequence, bytes(r.data)))
    topics = {ch.topic: (schemas[ch.schema_id].name, ch.message_encoding)
              for ch in channels.values()}
    return out, topics
