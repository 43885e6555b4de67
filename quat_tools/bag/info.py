"""
``attitude_tool info``: what a bag holds, and what attitude_tool would do with each topic.

A newcomer's first command on a recording: the storage, the files, the compression, the
duration, the message counts, every topic with its type, and which topics the tool would
read as which input (the default topic names) or could read with a ``--<input>-topic``
mapping (the topics of a type an input reads).
"""

from datetime import datetime, timezone

from . import reading
from .reading import DEFAULT_INPUT_TOPICS
from ..inputs import INPUTS, readers_of


def _option(name):
    return f"--{name.replace('_', '-')}-topic"


def use_of(conn):
    """Return what attitude_tool does with a connection, in words."""
    readers = readers_of(conn.msgtype, conn.topic)
    default = next((name for name, topic in DEFAULT_INPUT_TOPICS.items()
                    if topic == conn.topic), None)
    if default is not None and default in readers:
        return f'read as the {default} input (its default topic)'
    if default is not None:
        return (f'on the default topic of the {default} input, but of a type it does not '
                f'read: process refuses it; map another topic with {_option(default)}')
    if readers:
        return 'not read; map it: ' + ' or '.join(f'{_option(name)} {conn.topic}'
                                                  for name in readers)
    return 'not read (no input reads this type)'


def _when(ns):
    return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).isoformat(timespec='milliseconds')


def describe(path):
    """Return the lines ``attitude_tool info`` prints for the bag at path (BagError if none)."""
    reader = reading.open_reader(path)
    try:
        storages = getattr(reader.storage, 'storages', None)     # a bag directory
        files = reader.storage.files if storages is not None else []
        count = len(storages) if storages is not None else 1
        compression = (f'{reader.compression_format} ({reader.compression_mode})'
                       if reader.compression_mode else 'none')
        lines = [f'bag: {path}',
                 f'storage: {reading.storage_of(path)}, {count} file'
                 f"{'s' if count != 1 else ''}, compression {compression}"]
        if reader.message_count:
            lines.append(f'duration: {reader.duration * 1e-9:.3f} s, from '
                         f'{_when(reader.start_time)} to {_when(reader.end_time)} (bag time)')
        lines.append(f'messages: {reader.message_count}')
        if files:
            lines[-1] += f" in {', '.join(str(f.get('path', '?')) for f in files)}"
        conns = sorted(reader.connections, key=lambda c: (c.topic, c.msgtype))
        lines.append(f'topics: {len(conns)}')
        width = max((len(c.topic) for c in conns), default=0)
        types = max((len(c.msgtype) for c in conns), default=0)
        for conn in conns:
            lines.append(f'  {conn.topic:<{width}}  {conn.msgtype:<{types}}  '
                         f'{conn.msgcount:>8}  {use_of(conn)}')
        used = [f'{c.topic} as {name}' for c in conns for name, topic in
                DEFAULT_INPUT_TOPICS.items()
                if c.topic == topic and c.msgtype in INPUTS[name].msgtypes]
        lines.append('process reads: ' + (', '.join(used) if used else
                                          'nothing without a mapping (see above)'))
        return lines
    finally:
        reader.close()
