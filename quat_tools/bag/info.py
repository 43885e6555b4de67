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
from ..parameters import Settings


def _option(name):
    return f"--{name.replace('_', '-')}-topic"


def use_of(conn):
    """Return what attitude_tool does with a connection, in words."""
    readers = readers_of(conn.msgtype, conn.topic)
    default = next((name for name, topic in DEFAULT_INPUT_TOPICS.items()
                    if topic == conn.topic), None)
    if default is not None and default in readers:
        needs = INPUTS[default].needs
        return (f'read as the {default} input (its default topic)'
                + (f', with {needs} only' if needs else ''))
    if default is not None:
        return (f'on the default topic of the {default} input, but of a type it does not '
                f'read: process refuses it; map another topic with {_option(default)}')
    if readers:
        return 'not read; map it: ' + ' or '.join(f'{_option(name)} {conn.topic}'
                                                  for name in readers)
    return 'not read (no input reads this type)'


def reads(reader, conns):
    """
    Return what process reads of a bag by default, and whether that gives an attitude.

    The default topics of the inputs the default parameters read (as process takes them:
    reading.input_connections); none that moves the attitude: what would help.
    """
    settings = Settings()
    read = [(c.topic, name) for c in conns for name, topic in DEFAULT_INPUT_TOPICS.items()
            if c.topic == topic and c.msgtype in INPUTS[name].msgtypes]
    used = [(topic, name) for topic, name in read if INPUTS[name].subscribed(settings)]
    unread = [f'{topic} only with {INPUTS[name].needs}' for topic, name in read
              if not INPUTS[name].subscribed(settings)]
    text = ', '.join(f'{topic} as {name}' for topic, name in used) or 'nothing'
    if unread:
        text += f" ({'; '.join(unread)})"
    if not any(INPUTS[name].moves(settings) for _, name in used):
        text += (' - no attitude without a mapping'
                 + (reading.mapping_hint(reader, DEFAULT_INPUT_TOPICS, settings)
                    or ' (see above)'))
    return text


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
        lines.append('process reads: ' + reads(reader, conns))
        return lines
    finally:
        reader.close()
