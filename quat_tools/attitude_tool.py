"""
attitude_tool: attitude_node's job on recordings.

Subcommands: info, process, export, resample, replay, plot, compare, noise,
calibrate-magnetometer, calibrate-accelerometer.

Expected failures (a missing or damaged bag, a refused parameter, a missing optional
package) are one line on stderr and exit code 2; anything else is a bug and shows its
traceback.
"""

import argparse
from pathlib import Path
import signal
import sys

# Only the standard library here: the signal handlers are set before anything heavy
# (numpy, rosbags) is imported, so an early Ctrl-C also ends in the one-line message.

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130          # 128 + SIGINT
EXIT_TERMINATED = 143           # 128 + SIGTERM


# what an interrupted run leaves, said in its last line (set when a run knows better)
_left = {'replay': 'the messages published so far stay published'}


class Terminated(BaseException):
    """SIGTERM arrived: unwinds like KeyboardInterrupt, so that every cleanup runs."""


def _on_sigterm(signum, frame):
    raise Terminated()


def _add_input_options(parser):
    from .bag.reading import DEFAULT_INPUT_TOPICS
    from .inputs import INPUTS
    from .parameters import OFFLINE
    group = parser.add_argument_group("input topics (the node's inputs, as named in the bag)")
    for name, topic in DEFAULT_INPUT_TOPICS.items():
        group.add_argument(f"--{name.replace('_', '-')}-topic", dest=f'topic_{name}',
                           metavar='TOPIC', help=f'{INPUTS[name].msgtype}, default {topic}')
    parser.add_argument('-p', '--param', dest='params', action='append', default=[],
                        metavar='NAME:=VALUE',
                        help='an attitude_node parameter, e.g. -p increment_frame:=base; '
                        f"known: {', '.join(OFFLINE)}")
    parser.add_argument('--params-file', dest='params_files', action='append', default=[],
                        metavar='FILE', help='a params file as attitude_node takes it '
                        '(--ros-args --params-file): its /** or attitude_node entries; -p wins')


def _add_output_options(parser, progress=True):
    parser.add_argument('--quiet', action='store_true', help='print nothing but errors')
    if progress:
        parser.add_argument('--progress', action='store_true',
                            help='show a progress bar even when stderr is not a terminal')


def _add_window_options(parser):
    parser.add_argument('--start', metavar='T', help='write only from bag time T on: seconds '
                        "since the epoch, or +S after the bag's start (the run itself "
                        "starts at the bag's start)")
    parser.add_argument('--end', metavar='T', help='write only up to bag time T '
                        '(inclusive), as --start')


def _window(args):
    from .bag.processing import Window
    return Window(args.start, args.end)


def _rate(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not value >= 0.0:
        raise argparse.ArgumentTypeError(f'must be >= 0, got {text}')
    return value


def _positive(text):
    value = _rate(text)
    if not value > 0.0 or value == float('inf'):
        raise argparse.ArgumentTypeError(f'must be a finite number > 0, got {text}')
    return value


def _alignments(text):
    words = [w.strip() for w in text.split(',') if w.strip()]
    known = ('time', 'drift', 'body', 'base')
    if words == ['all']:
        return ('time', 'body', 'base')
    wrong = [w for w in words if w not in known]
    if wrong or not words:
        raise argparse.ArgumentTypeError(f"takes {', '.join(known)} (comma-separated) or all, "
                                         f'got {text!r}')
    return tuple(words)


def _count(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not an integer: {text!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be >= 1, got {text}')
    return value


def build_parser():
    """Return the argument parser of attitude_tool."""
    from .bag.export import FORMATS
    from .bag.reading import STORAGES
    parser = argparse.ArgumentParser(
        prog='attitude_tool', description='attitude_node on rosbag2 recordings.')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    i = sub.add_parser('info', help='what a bag holds and which topics the tool reads',
                       description='Print the storage, duration and message counts of '
                       'IN_BAG, every topic with its type, and which topics process would '
                       'read as which input, or could read with a --<input>-topic mapping.')
    i.add_argument('in_bag', metavar='IN_BAG')

    p = sub.add_parser('process', help='apply the node to a bag, write its outputs to a new '
                       'bag', description='Read the input topics of IN_BAG, apply exactly '
                       "attitude_node's rules and write /attitude, /rpy, /attitude_matrix, "
                       '/vector_rotated (and /tf, /attitude_imu when switched on) to '
                       "OUT_BAG, each output at its input's bag time. "
                       'With several inputs, or a folder of bags (a folder without '
                       'metadata.yaml), the last argument is an output folder: each bag '
                       'goes to OUT_DIR/<its name>, in parallel worker processes.')
    p.add_argument('paths', nargs='+', metavar='IN_BAG... OUT',
                   help='IN_BAG OUT_BAG, or IN_BAG_OR_FOLDER... OUT_DIR')
    p.add_argument('--jobs', type=_count, default=None, metavar='N',
                   help='worker processes for several bags (default: the number of cores)')
    _add_input_options(p)
    _add_window_options(p)
    p.add_argument('--storage', choices=STORAGES, help='output storage (default: as the input)')
    p.add_argument('--force', action='store_true', help='replace an existing OUT_BAG')
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='process the bags as one task each on this running dask.distributed '
                   "scheduler (tcp://host:8786; paths every worker sees); the 'cluster' "
                   'extra')
    p.add_argument('--keep-inputs', action='store_true',
                   help='also write every input message unchanged (topic, type, bag time, '
                   'bytes): the recorded and the processed streams in one bag')
    p.add_argument('--smooth', action='store_true',
                   help='imu_mode fused: the best attitude the recording allows, forward '
                   'and backward (not the live stream)')
    _add_output_options(p)

    r = sub.add_parser('replay', help='publish a bag onto live topics (like ros2 bag play)',
                       description='Publish the messages of IN_BAG in bag order with the '
                       'recorded timing, reliable and keep-all.')
    r.add_argument('in_bag', metavar='IN_BAG')
    r.add_argument('--rate', type=_rate, default=1.0,
                   help='time scale of the recorded timing; 0: as fast as flow control '
                   'allows (default 1)')
    r.add_argument('--clock', action='store_true', help='publish the bag time on /clock')
    r.add_argument('--topics', nargs='+', metavar='TOPIC', help='only these topics')
    r.add_argument('--wait-subscribers', type=_rate, default=0.0, metavar='SECONDS',
                   help='first wait up to SECONDS for a subscriber on every topic '
                   '(and on /clock with --clock)')
    r.add_argument('--loop', type=_count, default=1, metavar='N',
                   help='play the bag N times (each pass restarts the bag time)')
    r.add_argument('--start-offset', type=_rate, default=0.0, metavar='SECONDS',
                   help="start SECONDS of bag time after the bag's start")
    r.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                   help='publish topic FROM on TO (repeatable)')
    _add_output_options(r)

    e = sub.add_parser('export', help='the attitude stream of a bag as CSV',
                       description='Write the attitude stream process gives (one row per '
                       'attitude output) as CSV: stamp_ns,w,x,y,z,roll,pitch,yaw,wx,wy,wz '
                       '(wx, wy, wz: the body angular velocity from the row before; empty '
                       'on the first row and after a repeated or earlier stamp).')
    e.add_argument('in_bag', metavar='IN_BAG')
    e.add_argument('-o', '--output', required=True, metavar='FILE.csv')
    e.add_argument('--degrees', action='store_true',
                   help='roll, pitch, yaw in deg and wx, wy, wz in deg/s (default rad)')
    e.add_argument('--format', choices=FORMATS, default='csv',
                   help='csv (default) or tum: "stamp tx ty tz qx qy qz qw" lines, the '
                   'trajectory format evo reads (zero translation)')
    e.add_argument('--force', action='store_true', help='replace an existing FILE.csv')
    _add_input_options(e)
    _add_window_options(e)
    _add_output_options(e, progress=False)

    s = sub.add_parser('resample', help='the attitude stream at a fixed rate, by SLERP',
                       description='Write the attitude stream process gives, sampled '
                       'every 1/HZ s by SLERP (each run of stamps separately; a time jump '
                       'starts a new one), as /attitude and /rpy to OUT_BAG.')
    s.add_argument('in_bag', metavar='IN_BAG')
    s.add_argument('out_bag', metavar='OUT_BAG')
    s.add_argument('--rate', type=_positive, required=True, metavar='HZ')
    s.add_argument('--storage', choices=STORAGES, help='output storage (default: as the input)')
    s.add_argument('--force', action='store_true', help='replace an existing OUT_BAG')
    _add_input_options(s)
    _add_window_options(s)
    _add_output_options(s, progress=False)

    f = sub.add_parser('plot', help='a PNG of the recorded and the continuous attitude',
                       description='Plot the input quaternions as recorded against the '
                       'continuous output stream, and the continuous roll, pitch, yaw.')
    f.add_argument('in_bag', metavar='IN_BAG')
    f.add_argument('-o', '--output', required=True, metavar='FILE.png')
    f.add_argument('--force', action='store_true', help='replace an existing FILE.png')
    _add_input_options(f)
    _add_window_options(f)
    _add_output_options(f, progress=False)

    c = sub.add_parser('compare', help='the error of an attitude stream against a reference',
                       description='Compare the attitude topic of EST_BAG with a reference '
                       'topic of REF_BAG (QuaternionStamped, PoseStamped, Odometry, '
                       'TFMessage, ...; either may be a TUM or CSV file), by header stamps: '
                       "the reference by SLERP at each estimate's stamp; BROAD's total, "
                       'heading and inclination errors (e = q_est * conj(q_ref)), RMSE and '
                       'maximum in degrees; with --align the clock offset and drift and the '
                       'body and base rotations between the two estimated first.')
    c.add_argument('est_bag', metavar='EST_BAG')
    c.add_argument('ref_bag', metavar='REF_BAG')
    c.add_argument('--topic', default='/attitude', help='the estimate (default /attitude)')
    _add_window_options(c)            # of EST_BAG's bag time: the estimates compared
    c.add_argument('--ref-topic', help="the reference (default: the estimate's topic)")
    c.add_argument('--frames', nargs=2, metavar=('PARENT', 'CHILD'),
                   default=('world', 'base_link'),
                   help='the transform to read from a TFMessage topic (default world '
                   'base_link)')
    c.add_argument('--time-offset', type=float, default=0.0, metavar='S',
                   help='seconds added to the reference stamps (default 0)')
    c.add_argument('--max-gap', type=_positive, default=0.1, metavar='S',
                   help='estimates in a gap of the reference longer than S are left out '
                   '(default 0.1)')
    c.add_argument('--align-heading', action='store_true',
                   help='first remove the constant heading offset (for a relative heading); '
                   'with --align base: the base rotation is a turn about the vertical only')
    c.add_argument('--align', metavar='WHAT', type=_alignments, default=(),
                   help='estimate and apply, comma-separated: time (the clock offset), drift '
                   '(and a linear drift), body (the body rotation R), base (the base rotation '
                   'L: q_ref ~ L q_est R), or all')
    c.add_argument('--max-offset', type=_positive, default=1.0, metavar='S',
                   help='--align time searches the offset within +-S seconds (default 1)')
    c.add_argument('--nees', action='store_true',
                   help="the NEES of the estimate's covariance (EST_BAG's attitude_imu) against "
                   'the error: inclination only (2 DoF) with --align-heading, else 3 DoF')
    c.add_argument('--covariance-topic', default='/attitude_imu', metavar='TOPIC',
                   help='the Imu topic of EST_BAG with the covariance (default /attitude_imu)')
    c.add_argument('--json', metavar='OUT.json', help='write the summary as JSON')
    c.add_argument('-o', '--output', metavar='errors.csv', help='one row per compared stamp')
    c.add_argument('--plot', metavar='errors.png', help='the errors over time')
    c.add_argument('--force', action='store_true', help='replace existing outputs')
    _add_output_options(c, progress=False)

    n = sub.add_parser('noise', help="the gyro's and accelerometer's noise from a recording at "
                       'rest (Allan deviation)', description='From a recording of the IMU '
                       'standing still: the overlapping Allan deviation of each gyro and '
                       'accelerometer axis, and per axis the white noise density N, the bias '
                       "instability B and the random walk K (IEEE Std 952; Kalibr's units), "
                       'and the mean rate (a gyro_bias).')
    n.add_argument('in_bag', metavar='IN_BAG')
    n.add_argument('--imu-topic', default='/imu', help='sensor_msgs/msg/Imu, default /imu')
    _add_window_options(n)
    n.add_argument('--json', metavar='OUT.json', help='every figure, with the curves')
    n.add_argument('--yaml', metavar='imu.yaml', help="Kalibr's imu.yaml (the worst axis)")
    n.add_argument('--params', metavar='OUT.yaml', help='a params file for attitude_node and '
                   'attitude_tool: gyro_noise_density, gyro_bias_random_walk, gyro_bias')
    n.add_argument('--plot', metavar='allan.png', help='the Allan deviation, with the fits')
    n.add_argument('--force', action='store_true', help='replace existing outputs')
    _add_output_options(n)

    m = sub.add_parser('calibrate-magnetometer', help='hard and soft iron from a recording '
                       'turned through many directions', description='Fit m_cal = A (m - b) '
                       'to the magnetometer readings (b the hard-iron offset, A the soft '
                       "iron: MATLAB magcal's convention, det(A) = 1); readings that span too "
                       'few directions are refused.')
    m.add_argument('in_bag', metavar='IN_BAG')
    m.add_argument('--topic', default='/magnetic_field',
                   help='sensor_msgs/msg/MagneticField, default /magnetic_field')
    m.add_argument('--fit', choices=('sphere', 'diagonal', 'full'), default='full',
                   help='sphere: A = I; diagonal: axis scales; full (default): scales and skew')
    _add_window_options(m)
    m.add_argument('--json', metavar='OUT.json')
    m.add_argument('--params', metavar='OUT.yaml',
                   help='a params file: magnetometer_offset, magnetometer_matrix')
    m.add_argument('--plot', metavar='fit.png', help='raw and corrected readings')
    m.add_argument('--force', action='store_true', help='replace existing outputs')
    _add_output_options(m)

    a = sub.add_parser('calibrate-accelerometer', help='offset, scales and misalignment from '
                       'rests in six or more orientations', description='Find the rests (as '
                       'imu_mode fused finds them) and fit f = M (a - o) so that every rest '
                       'reads standard gravity: six distinct poses give offset and scales, '
                       'nine or more also the misalignment.')
    a.add_argument('in_bag', metavar='IN_BAG')
    a.add_argument('--imu-topic', default='/imu', help='sensor_msgs/msg/Imu, default /imu')
    _add_window_options(a)
    a.add_argument('--json', metavar='OUT.json')
    a.add_argument('--params', metavar='OUT.yaml', help='a params file: accel_offset, '
                   'accel_matrix')
    a.add_argument('--force', action='store_true', help='replace existing outputs')
    a.add_argument('-p', '--param', dest='params_given', action='append', default=[],
                   metavar='NAME:=VALUE', help='the rest detection: fusion_rest_time, '
                   'fusion_rest_gyro, fusion_rest_acc')
    _add_output_options(a)
    return parser


def _progress_factory(args):
    if args.quiet or not (getattr(args, 'progress', False) or sys.stderr.isatty()):
        return None
    from .bag.reading import need
    tqdm = need('tqdm').tqdm

    def make(total):
        return tqdm(total=total, unit='msg', file=sys.stderr, dynamic_ncols=True)
    return make


def _topics(args):
    """Return the topics mapped on the command line, {input: topic} (the rest default)."""
    from .bag.reading import DEFAULT_INPUT_TOPICS
    return {name: getattr(args, f'topic_{name}') for name in DEFAULT_INPUT_TOPICS
            if getattr(args, f'topic_{name}') is not None}


def _settings(args):
    from .parameters import offline_settings, params_file_values, parse_assignment
    values = {}
    for path in getattr(args, 'params_files', []):
        values.update(params_file_values(path))
    values.update(parse_assignment(text) for text in args.params)
    return offline_settings(values)


def main(argv=None):
    """
    Run attitude_tool; return the exit code.

    SIGINT and SIGTERM end a run cleanly: the temporary output is removed, one line says
    so, and the exit code is 130 or 143.
    """
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return _run(argv)
    except (KeyboardInterrupt, Terminated) as exc:
        name = 'SIGTERM' if isinstance(exc, Terminated) else 'SIGINT'
        command = (argv if argv is not None else sys.argv[1:])[:1]
        done = _left.get(command[0] if command else '', 'no output left behind')
        print(f'attitude_tool: interrupted ({name}); {done}', file=sys.stderr)
        return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED


def _process(args, say):
    """Run process on one bag (IN_BAG OUT_BAG) or on many (... OUT_DIR); the exit code."""
    from .bag import many
    from .bag.reading import BagError
    if len(args.paths) < 2:
        raise BagError('process needs an input and an output: IN_BAG OUT_BAG, or '
                       'IN_BAG_OR_FOLDER... OUT_DIR')
    *inputs, out = args.paths
    settings = _settings(args)
    if len(inputs) == 1 and many.is_bag(inputs[0]) and args.scheduler is None:
        from .bag.processing import process
        summary = process(inputs[0], out, settings, topics=_topics(args),
                          storage=args.storage, force=args.force,
                          progress=_progress_factory(args), smooth=args.smooth,
                          window=_window(args), keep_inputs=args.keep_inputs)
        for line in summary.lines():
            say(line)
        say(f'wrote {out}')
        return 0
    pairs = many.plan(many.expand(inputs), out)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BagError(f'{out}: exists and is not a folder (the output of several bags is '
                       'a folder)')
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    _left['process'] = 'the bags finished so far are kept, no partial output left'

    def report(o):
        if o.error:
            print(f'{o.bag}: failed: {o.error}', file=sys.stderr, flush=True)
        else:
            on = f' (worker {o.worker})' if o.worker else ''
            say(f'{o.bag}: read {o.read}, wrote {o.written}, rejected {o.rejected} '
                f'messages -> {o.out}{on}', flush=True)
    try:
        outcomes = many.process_many(pairs, settings, topics=_topics(args),
                                     storage=args.storage, force=args.force,
                                     jobs=args.jobs, on_outcome=report, smooth=args.smooth,
                                     window=(args.start, args.end),
                                     keep_inputs=args.keep_inputs,
                                     scheduler=args.scheduler)
    finally:
        if created and not any(out.iterdir()):
            out.rmdir()                          # nothing succeeded: no output folder
    ok = [o for o in outcomes if not o.error]
    say(f'total: {len(ok)} of {len(outcomes)} bags processed, read '
        f'{sum(o.read for o in ok)}, wrote {sum(o.written for o in ok)}, rejected '
        f'{sum(o.rejected for o in ok)} messages'
        + (f'; {len(outcomes) - len(ok)} failed' if len(ok) < len(outcomes) else ''))
    return 0 if len(ok) == len(outcomes) else EXIT_ERROR


CALIBRATIONS = ('noise', 'calibrate-magnetometer', 'calibrate-accelerometer')


def _calibrate(args, say):
    """Run noise, calibrate-magnetometer or calibrate-accelerometer; the exit code."""
    from .bag import calibrate
    window = calibrate.window_of(args.start, args.end)
    progress = _progress_factory(args)
    if args.command == 'noise':
        result = calibrate.noise(args.in_bag, args.imu_topic, window, progress)
        outputs = {args.json: calibrate.json_text(result),
                   args.yaml: calibrate.kalibr_yaml(result) if args.yaml else None,
                   args.params: calibrate.params_yaml(calibrate.noise_params(result), 'noise')
                   if args.params else None,
                   args.plot: calibrate.allan_figure(result) if args.plot else None}
        lines = calibrate.noise_lines(result)
    elif args.command == 'calibrate-magnetometer':
        result = calibrate.magnetometer(args.in_bag, args.topic, args.fit, window, progress)
        outputs = {args.json: calibrate.json_text(result),
                   args.params: calibrate.params_yaml(calibrate.magnetometer_params(result),
                                                      'calibrate-magnetometer')
                   if args.params else None,
                   args.plot: calibrate.field_figure(result, args.in_bag, args.topic, window)
                   if args.plot else None}
        lines = [f"{result['topic']}: {result['readings']} readings, {result['fit']} fit: "
                 f"offset {result['offset']} T, field norm {result['field_norm']:.6g} T, "
                 f"residual {result['residual_rms']:.3g} T RMS, coverage "
                 f"{result['coverage']:.2f}", f"matrix {result['matrix']}"]
    else:
        from .parameters import offline_settings, parse_assignment
        settings = offline_settings(dict(parse_assignment(text)
                                         for text in args.params_given))
        result = calibrate.accelerometer(args.in_bag, args.imu_topic, settings, window,
                                         progress)
        outputs = {args.json: calibrate.json_text(result),
                   args.params: calibrate.params_yaml(calibrate.accelerometer_params(result),
                                                      'calibrate-accelerometer')
                   if args.params else None}
        lines = [f"{result['topic']}: {result['rests']} distinct rests, {result['fit']} fit: "
                 f"offset {result['offset']} m/s^2, residual {result['residual_rms']:.3g} "
                 'm/s^2 RMS', f"matrix {result['matrix']}"]
    calibrate.write({k: v for k, v in outputs.items() if k is not None and v is not None},
                    args.force)
    for line in lines:
        say(line)
    return 0


def _run(argv):
    """Parse the command line and run one subcommand; expected failures: exit code 2."""
    from .bag.reading import BagError, MissingDependency
    from .parameters import ParameterError
    args = build_parser().parse_args(argv)
    say = (lambda *a, **k: None) if getattr(args, 'quiet', False) else print
    try:
        if args.command == 'info':
            from .bag.info import describe
            for line in describe(args.in_bag):
                print(line)
        elif args.command == 'process':
            return _process(args, say)
        elif args.command == 'export':
            from .bag.export import export_csv
            rows = export_csv(args.in_bag, args.output, _settings(args), topics=_topics(args),
                              degrees=args.degrees, force=args.force, fmt=args.format,
                              window=_window(args))
            say(f'wrote {args.output}: {rows} attitudes')
        elif args.command == 'resample':
            from .bag.export import resample
            n = resample(args.in_bag, args.out_bag, _settings(args), args.rate,
                         topics=_topics(args), storage=args.storage, force=args.force,
                         window=_window(args))
            say(f'wrote {args.out_bag}: {n} attitudes at {args.rate:g} Hz')
        elif args.command == 'replay':
            from .bag.replay import parse_remap, replay
            count = replay(args.in_bag, rate=args.rate, clock=args.clock, topics=args.topics,
                           wait_subscribers=args.wait_subscribers,
                           progress=_progress_factory(args), log=say, loop=args.loop,
                           start_offset=args.start_offset,
                           remap=[parse_remap(text) for text in args.remap])
            say(f'published {count} messages')
        elif args.command == 'compare':
            from .bag import compare
            est = compare.read_attitudes(args.est_bag, args.topic, args.frames,
                                         window=_window(args))
            ref = compare.read_attitudes(args.ref_bag, args.ref_topic or args.topic,
                                         args.frames)
            covariances = (compare.read_covariances(args.est_bag, args.covariance_topic)
                           if args.nees else None)
            result = compare.compare(est, ref, args.time_offset, args.max_gap,
                                     args.align_heading, args.align, args.max_offset,
                                     covariances)
            compare.write_outputs(result, args.json, args.output, args.plot, args.force)
            for line in compare.lines(result):
                say(line)
        elif args.command in CALIBRATIONS:
            return _calibrate(args, say)
        else:
            from .bag.plot import plot
            settings = _settings(args)
            out = Path(args.output)
            if out.exists() and not args.force:
                raise BagError(f'{out}: exists; not overwritten without --force')
            data = plot(args.in_bag, out, settings, topics=_topics(args),
                        window=_window(args))
            say(f"wrote {out}: {len(data['times_s'])} attitudes, "
                f"{sum(len(t) for t, _ in data['inputs'].values())} recorded")
    except ParameterError as exc:
        print(f'attitude_tool: error: invalid parameter: {exc}', file=sys.stderr)
        return EXIT_ERROR
    except (BagError, MissingDependency) as exc:
        print(f'attitude_tool: error: {exc}', file=sys.stderr)
        return EXIT_ERROR
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
