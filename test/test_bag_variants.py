"""
The bags rosbag2 writes, in every variant, and ``attitude_tool info``.

Split into files, zstd file and message compression, metadata versions 4 to 9, bare
storage files, a metadata QoS that differs from the storage's, topics of unknown types,
empty inputs.

Each variant holds the same messages as a plain reference bag and must give exactly the
reference's output (or a one-line error, exit 2, where it cannot be read).
"""

from pathlib import Path
import shutil

from bag_factory import (imu, orientation_msg, quaternion, read_bag, SEC, STORE, TYPES,
                         vector, write_bag)
from helpers import tool
import numpy as np
import pytest
from quat_tools import core
from quat_tools.bag import reading
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from ruamel.yaml import YAML

EXT = {'sqlite3': '.db3', 'mcap': '.mcap'}
QOS = [{'history': 3, 'depth': 0, 'reliability': 1, 'durability': 2,
        'deadline': {'sec': 2147483647, 'nsec': 4294967295},
        'lifespan': {'sec': 2147483647, 'nsec': 4294967295}, 'liveliness': 1,
        'liveliness_lease_duration': {'sec': 2147483647, 'nsec': 4294967295},
        'avoid_ros_namespace_conventions': False}]


def records(n=90):
    """Return [(topic, bag_ns, msg)]: a tumble in increments and orientations, vectors."""
    out = []
    qs = core.from_axis_angle([0.3, 0.2, 1.0], 0.15 * np.arange(n))
    for k in range(n):
        ns = 5 * SEC + k * 10**7
        out.append(('/increment', ns, quaternion(core.from_axis_angle([1, 0, 0], 0.1), ns)))
        if k % 7 == 0:
            out.append(('/orientation', ns + 1, quaternion(-qs[k] if k % 2 else qs[k], ns + 1)))
        if k % 5 == 0:
            out.append(('/vector', ns + 2, vector([0.0, 1.0, 0.0], ns + 2)))
    return out


def write(path, recs, storage, compression=None, types=None):
    """Write a bag with rosbags, optionally zstd-compressed ('file' or 'message')."""
    types = {**{t: TYPES[t[1:]] for t, _, _ in recs if t[1:] in TYPES}, **(types or {})}
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    writer = Writer(path, version=9, storage_plugin=plugin)
    if compression:
        writer.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    with writer:
        conns = {}
        for topic, ns, msg in recs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, types[topic], typestore=STORE)
            writer.write(conns[topic], ns, STORE.serialize_cdr(msg, types[topic]))
    return path


def load(path):
    yaml = YAML(typ='safe')
    return yaml, yaml.load((path / 'metadata.yaml').read_text())


def save(path, yaml, meta):
    with open(path / 'metadata.yaml', 'w') as f:
        yaml.dump(meta, f)


def split(path, recs, storage, parts=3):
    """Write recs as one bag of `parts` storage files, as rosbag2's --max-bag-size does."""
    path.mkdir()
    chunks = np.array_split(np.arange(len(recs)), parts)
    files, counts = [], {}
    for k, chunk in enumerate(chunks):
        part = write(path.parent / f'part{k}', [recs[i] for i in chunk], storage)
        _, meta = load(part)
        info = meta['rosbag2_bagfile_information']
        name = f'{path.name}_{k}{EXT[storage]}'
        shutil.move(part / info['relative_file_paths'][0], path / name)
        files.append({'path': name, 'starting_time': info['starting_time'],
                      'duration': info['duration'], 'message_count': info['message_count']})
        for t in info['topics_with_message_count']:
            counts.setdefault(t['topic_metadata']['name'], [t, 0])[1] += t['message_count']
        if k == 0:
            first = meta
        shutil.rmtree(part)
    info = first['rosbag2_bagfile_information']
    info['relative_file_paths'] = [f['path'] for f in files]
    info['files'] = files
    info['message_count'] = sum(f['message_count'] for f in files)
    start = files[0]['starting_time']['nanoseconds_since_epoch']
    end = max(f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
              for f in files)
    info['duration'] = {'nanoseconds': end - start}
    info['topics_with_message_count'] = [{**t, 'message_count': n} for t, n in counts.values()]
    save(path, YAML(typ='safe'), first)
    return path


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    """Return the output of the plain bag, {storage: {topic: [(bag_ns, msg)]}}."""
    out = {}
    root = tmp_path_factory.mktemp('reference')
    for storage in EXT:
        bag = write(root / f'in_{storage}', records(), storage)
        run = tool('process', bag, root / f'out_{storage}')
        assert run.returncode == 0, run.stderr
        out[storage] = read_bag(root / f'out_{storage}')
    return out


def same(got, expected):
    assert sorted(got) == sorted(expected)
    for topic in expected:
        assert [t for t, _ in got[topic]] == [t for t, _ in expected[topic]]
        assert [STORE.serialize_cdr(m, type(m).__msgtype__) for _, m in got[topic]] == \
            [STORE.serialize_cdr(m, type(m).__msgtype__) for _, m in expected[topic]]


def storage_files(path):
    return sorted(p.name for p in Path(path).iterdir() if p.name != 'metadata.yaml')


def processed(bag, out, *args):
    run = tool('process', bag, out, *args)
    assert run.returncode == 0, run.stderr
    return read_bag(out)


@pytest.mark.parametrize('storage', list(EXT))
def test_a_split_bag_is_read_across_its_files(tmp_path, storage, reference):
    bag = split(tmp_path / 'split', records(), storage)
    assert len(storage_files(bag)) == 3
    same(processed(bag, tmp_path / 'out'), reference[storage])
    assert storage_files(tmp_path / 'out')[0].endswith(EXT[storage])   # its storage
    info = tool('info', bag)
    assert info.returncode == 0 and f'{storage}, 3 files' in info.stdout


@pytest.mark.parametrize('storage', list(EXT))
def test_a_split_bag_is_read_in_the_blocks_of_one_file(tmp_path, storage, monkeypatch):
    # blocks end at the read bound, not where a file ends: the batch rules see the same
    # runs (the numpy lanes round by where a run is cut)
    monkeypatch.setattr(reading, 'READ_BLOCK', 50)
    cuts = []
    for bag in (write(tmp_path / 'one', records(), storage),
                split(tmp_path / 'split', records(), storage)):
        reader = reading.open_reader(bag)
        try:
            found = list(reading.blocks(reader, reader.connections))
        finally:
            reader.close()
        cuts.append([(len(b), b.bag_ns[0], [b.connections[i].topic for i in b.ids])
                     for b in found])
    assert [n for n, _, _ in cuts[0]] == [50, 50, 21]
    assert cuts[0] == cuts[1]


@pytest.mark.parametrize('compression', ['file', 'message'])
@pytest.mark.parametrize('storage', list(EXT))
def test_zstd_compressed_bags(tmp_path, storage, compression, reference):
    bag = write(tmp_path / 'zstd', records(), storage, compression)
    if compression == 'file':
        assert storage_files(bag)[0].endswith(EXT[storage] + '.zstd')
    same(processed(bag, tmp_path / 'out'), reference[storage])
    assert storage_files(tmp_path / 'out')[0].endswith(EXT[storage])   # its storage
    info = tool('info', bag)
    assert f'compression zstd ({compression})' in info.stdout


@pytest.mark.parametrize('version', [4, 5, 6, 7, 8, 9])
def test_metadata_versions_4_to_9(tmp_path, version, reference):
    bag = write(tmp_path / 'bag', records(), 'sqlite3')
    yaml, meta = load(bag)
    info = meta['rosbag2_bagfile_information']
    info['version'] = version
    for t in info['topics_with_message_count']:
        if version < 9:          # before 9 the profiles are one YAML string
            t['topic_metadata']['offered_qos_profiles'] = ''
        if version < 8:
            t['topic_metadata'].pop('type_description_hash', None)
    if version < 6:
        info.pop('custom_data', None)
        info.pop('ros_distro', None)
    if version < 5:
        info.pop('files', None)
    save(bag, yaml, meta)
    same(processed(bag, tmp_path / 'out'), reference['sqlite3'])


@pytest.mark.parametrize('storage', list(EXT))
def test_bare_storage_files(tmp_path, storage, reference):
    bag = write(tmp_path / 'bag', records(), storage)
    (bare,) = [bag / f for f in storage_files(bag)]
    same(processed(bare, tmp_path / 'out'), reference[storage])
    assert storage_files(tmp_path / 'out')[0].endswith(EXT[storage])


@pytest.mark.parametrize('storage', list(EXT))
def test_a_metadata_qos_that_differs_from_the_storage_loses_nothing(
        tmp_path, storage, reference):
    bag = write(tmp_path / 'bag', records(), storage)
    yaml, meta = load(bag)
    for t in meta['rosbag2_bagfile_information']['topics_with_message_count']:
        t['topic_metadata']['offered_qos_profiles'] = QOS
    save(bag, yaml, meta)
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:              # the defect this guards against
        assert not any(True for _ in reader.messages(connections=reader.connections))
    same(processed(bag, tmp_path / 'out'), reference[storage])


def test_a_metadata_count_above_what_the_storage_holds_is_an_error(tmp_path):
    bag = write(tmp_path / 'bag', records(), 'sqlite3')
    yaml, meta = load(bag)
    for t in meta['rosbag2_bagfile_information']['topics_with_message_count']:
        if t['topic_metadata']['name'] == '/vector':
            t['message_count'] += 5
    save(bag, yaml, meta)
    run = tool('process', bag, tmp_path / 'out')
    assert run.returncode == 2 and 'Traceback' not in run.stderr
    assert run.stderr.count('\n') == 1
    assert 'read fewer messages than metadata.yaml counts (/vector 18 of 23)' in run.stderr
    assert not (tmp_path / 'out').exists()


def test_unknown_types_beside_known_ones_are_left_alone(tmp_path, reference):
    recs = records()
    from rosbags.typesys import get_types_from_msg
    store = STORE
    custom = 'my_robot_msgs/msg/Status'
    store.register(get_types_from_msg('uint8 level\nstring text', custom))
    status = store.types[custom](level=1, text='ok')
    recs.insert(3, ('/status', 5 * SEC + 5, status))
    bag = write(tmp_path / 'bag', recs, 'sqlite3', types={'/status': custom})
    same(processed(bag, tmp_path / 'out'), reference['sqlite3'])
    info = tool('info', bag)
    assert 'my_robot_msgs/msg/Status' in info.stdout
    assert 'not read (no input reads this type)' in info.stdout


@pytest.mark.parametrize('storage', list(EXT))
def test_input_topics_without_messages_are_one_line(tmp_path, storage):
    bag = write(tmp_path / 'bag', [('/status', SEC, vector([0, 0, 1], SEC))], storage,
                types={'/status': 'geometry_msgs/msg/Vector3Stamped'})
    for command in (['process', bag, tmp_path / 'out'], ['plot', bag, '-o', tmp_path / 'f.png']):
        run = tool(*command)
        assert run.returncode == 2 and 'Traceback' not in run.stderr, run.stderr
        assert run.stderr.count('\n') == 1
        assert 'no message on any input topic' in run.stderr
        assert 'none of them gives an attitude (--vector-topic /status would only add' in \
            run.stderr
    assert not (tmp_path / 'out').exists() and not (tmp_path / 'f.png').exists()


def test_info_names_the_topics_and_what_the_tool_does_with_them(tmp_path):
    recs = [('/imu', SEC + k, imu(SEC + k)) for k in range(5)]
    recs += [('/odom', SEC + k, orientation_msg('Odometry', [1, 0, 0, 0], SEC + k))
             for k in range(3)]
    recs += [('/tf', SEC, orientation_msg('TFMessage', [1, 0, 0, 0], SEC))]
    recs += [('/robot1/tf_static', SEC, orientation_msg('TFMessage', [1, 0, 0, 0], SEC))]
    recs += [('/orientation', SEC + 9, vector([1, 0, 0], SEC))]
    bag = write_bag(tmp_path / 'bag', recs, 'mcap', types={
        '/odom': 'nav_msgs/msg/Odometry', '/tf': 'tf2_msgs/msg/TFMessage',
        '/robot1/tf_static': 'tf2_msgs/msg/TFMessage',
        '/orientation': 'geometry_msgs/msg/Vector3Stamped'})
    run = tool('info', bag)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert lines[0] == f'bag: {bag}'
    assert lines[1] == 'storage: mcap, 1 file, compression none'
    assert lines[2].startswith('duration: 0.000 s, from 1970-01-01T00:00:01.000+00:00')
    assert lines[3].startswith('messages: 11')
    assert lines[4] == 'topics: 5'
    rows = {line.split()[0]: line for line in lines[5:10]}
    assert rows['/imu'].split()[1:3] == ['sensor_msgs/msg/Imu', '5']
    assert rows['/imu'].endswith('read as the imu input (its default topic)')
    assert rows['/odom'].endswith('not read; map it: --orientation-topic /odom')
    # the dynamic /tf is never offered as the static mountings; a static tree is
    assert rows['/tf'].endswith('not read; map it: --orientation-topic /tf')
    assert rows['/robot1/tf_static'].endswith('not read; map it: --orientation-topic '
                                              '/robot1/tf_static or --tf-static-topic '
                                              '/robot1/tf_static')
    assert 'of a type it does not read: process refuses it' in rows['/orientation']
    assert lines[10] == 'process reads: /imu as imu'
    assert len(lines) == 11


def test_info_errors_are_one_line(tmp_path):
    for path in (tmp_path / 'missing', tmp_path):
        run = tool('info', path)
        assert run.returncode == 2 and run.stderr.count('\n') == 1, run.stderr
        assert 'Traceback' not in run.stderr
