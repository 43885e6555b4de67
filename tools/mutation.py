"""
Mutation run of the suite: realistic hand-made bugs, one at a time; the suite must fail.

Each mutation replaces one exact piece of code (it must occur exactly once) in a copy of
the repository, and runs the tests named for it against that copy (the copy comes first
on PYTHONPATH, so the installed package and the console scripts run the mutated code). A
mutation is killed when those tests fail. Usage, from the repository root:

    .venv/bin/python tools/mutation.py            # all, a table and the score at the end
    .venv/bin/python tools/mutation.py tie_zero   # some, by name

The tests of every mutation are first run on an unchanged copy, and must pass there.
Exit code 0 when every mutation was killed. The ROS mutations start real nodes over DDS
(loopback, the domain of the environment or 76).
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]

CORE = ['test/test_streams.py', 'test/test_tracker.py', 'test/test_ties.py',
        'test/test_properties.py', 'test/test_convert.py', 'test/test_algebra.py',
        'test/test_extremes.py', 'test/test_doctests.py', 'test/test_rpy_chain.py']
ENGINE = ['test/test_engine_rules.py', 'test/test_batch.py', 'test/test_parameters.py']
BAGS = ['test/test_bag_writer.py', 'test/test_attitude_tool.py']
FRAMES = ['test/test_frames.py']
CLOSED = ['test/test_closed_forms.py']
TRUNCATED = ['test/test_truncated.py']
FUSION = ['test/test_fusion.py']
COMPARE = ['test/test_compare.py']
COVARIANCE = ['test/test_covariance.py', 'test/test_tf_imu.py']
NED = ['test/test_output_convention.py']
RECORDINGS = ['test/test_orientation_types.py', 'test/test_bag_variants.py',
              'test/test_rpy_restart.py', 'test/test_tf_imu.py', 'test/test_many.py',
              'test/test_plot.py']

TIMED = ['test/test_batch.py::test_feed_many_with_stamp_timing_is_feed_one_by_one',
         'test/test_batch.py::test_the_queue_bound_under_stamp_timing_is_feed',
         'test/test_batch.py::test_feed_many_with_stamp_timing_is_feed_for_generated_streams']

# name, file, original, mutated, tests
MUTATIONS = [
    ('tie_zero', 'quat_tools/core/_streams.py', 'TIE = 1e-12', 'TIE = 0.0', CORE),
    ('tie_wider', 'quat_tools/core/_streams.py', 'TIE = 1e-12', 'TIE = 1e-11', CORE),
    ('products_restart_at_a_tie', 'quat_tools/core/_streams.py',
     'restarts = (np.abs(dots) <= TIE) & given_rows', 'restarts = np.abs(dots) <= TIE', CORE),
    ('continuity_forgets_the_block_before', 'quat_tools/core/_streams.py',
     '        else:\n            sign *= carry\n', '        else:\n            pass\n',
     ['test/test_block_paths.py']),
    ('continuity_restart_keeps_the_carry', 'quat_tools/core/_streams.py',
     '            sign[~after] *= carry\n', '            sign *= carry\n',
     ['test/test_block_paths.py']),
    ('block_norm_of_squares_that_underflow', 'quat_tools/core/_algebra.py',
     '    if np.all(n2 > _PLAIN_SQUARES[0]) and np.all(n2 < _PLAIN_SQUARES[1]):\n'
     '        return np',
     '    if True:\n        return np', ['test/test_algebra.py', 'test/test_extremes.py']),
    ('tracker_flips_at_a_tie', 'quat_tools/core/_tracker.py',
     'z * p[3] < -TIE:', 'z * p[3] < 0.0:', CORE),
    ('tracker_product_reassociated', 'quat_tools/core/_tracker.py',
     'x = a * f + b * e + c * h - d * g', 'x = a * f + (b * e + c * h) - d * g', CORE),
    ('compose_keeps_every_sign', 'quat_tools/core/_streams.py',
     'sign = 1.0 - 2.0 * (negatives & 1)\n', 'sign = 1.0 + 0.0 * negatives\n', CORE),
    ('tracker_rate_increment_reassociated', 'quat_tools/core/_tracker.py',
     '                s = _sin(half) / rate', '                s = _sin(half) * (1.0 / rate)',
     CORE),
    ('tracker_skips_the_dot_of_a_turning_increment', 'quat_tools/core/_tracker.py',
     '(not increment or q[0] < 0.0)', '(not increment or q[0] > 0.0)', CORE),
    ('tracker_composes_tiny_increments_unscaled', 'quat_tools/core/_tracker.py',
     'not _PRODUCT_LOW < n2 < _PRODUCT_HIGH', 'not 0.0 < n2 < math.inf', CORE),
    ('huge_integers_overflow_unchecked', 'quat_tools/core/_algebra.py',
     '        except OverflowError:                  # a Python int beyond the float64 range\n',
     '        except ZeroDivisionError:\n', CORE),
    ('norm_overflow_unchecked', 'quat_tools/core/_algebra.py',
     '    if np.any(beyond):\n', '    if False:\n', CORE),
    ('frames_unchecked', 'quat_tools/core/_algebra.py',
     "    if not (isinstance(frame, str) and frame in ('body', 'base')):",
     '    if False:', CORE + ['test/test_interp.py']),
    ('history_truncates_fractional_stamps', 'quat_tools/core/_interp.py',
     '    if isinstance(value, (float, np.floating)) and not (math.isfinite(value)\n',
     '    if isinstance(value, (float, np.floating)) and not (math.isfinite(value) or 1\n',
     ['test/test_interp.py']),
    ('rpy_ties_prefer_the_second_form', 'quat_tools/core/_rpy.py',
     'return second < first - FORM_TIE', 'return second <= first + FORM_TIE', CORE),
    ('rpy_shortcut_too_wide', 'quat_tools/core/_rpy.py',
     'if not (near < 1.0).all():', 'if not (near < 12.0).all():', CORE),
    ('rpy_step_shortcut_too_wide', 'quat_tools/core/_rpy.py',
     '    if fr * fr + fp * fp + fy * fy < 1.0:', '    if fr * fr + fp * fp + fy * fy < 12.0:',
     CORE),
    ('rpy_step_no_turn_shortcut_too_wide', 'quat_tools/core/_rpy.py',
     '    if dr * dr + dp * dp + dy * dy < 1.0:', '    if dr * dr + dp * dp + dy * dy < 12.0:',
     CORE),
    ('rpy_other_form_shortcut_at_a_restart', 'quat_tools/core/_rpy.py',
     'if near is None and state is not None and (restart is None or not restart.any()):',
     'if near is None and state is not None:', CORE),
    ('rpy_other_form_step_at_a_restart', 'quat_tools/core/_rpy.py',
     '    if out is None and not restart:', '    if out is None:', CORE),
    ('compose_takes_far_rows_as_they_are', 'quat_tools/core/_streams.py',
     '_NORM_PRODUCT = 64.0', '_NORM_PRODUCT = 6400.0', CORE),
    ('compose_short_runs_unbounded', 'quat_tools/core/_streams.py',
     'slack = min(0.5, ', 'slack = min(50.0, ', CORE),
    ('make_continuous_on_raw_dots', 'quat_tools/core/_streams.py',
     '_NEAR_UNIT = 1e-6', '_NEAR_UNIT = 1e300', CORE),
    ('rpy_no_turn_step_keeps_pitch_turns', 'quat_tools/core/_rpy.py',
     '        tp = 0.0 if restart else tp + 0.0', '        tp = tp + 0.0', CORE),
    ('angular_velocity_overflow_unchecked', 'quat_tools/core/_interp.py',
     '    bad = ~np.isfinite(rates).all(axis=-1)\n',
     '    bad = np.zeros(len(rates), dtype=bool)\n', CORE + ['test/test_interp.py']),
    ('rpy_fold_keeps_minus_pi', 'quat_tools/core/_kernels.py',
     'angle + _TWO_PI * (angle <= -pi)', 'angle + _TWO_PI * (angle < -pi)', CORE),
    ('rpy_step_shortcut_keeps_pitch_turns', 'quat_tools/core/_rpy.py',
     '        tp = 0.0 if restart else tp + kp', '        tp = tp + kp', CORE),
    ('rpy_shortcut_drops_the_first_turns', 'quat_tools/core/_rpy.py',
     '        turns.append(rounded)', '        rounded[0] = 0.0\n        turns.append(rounded)',
     CORE),
    ('rpy_tie_without_margin', 'quat_tools/core/_rpy.py',
     'return second < first - FORM_TIE', 'return second < first', CORE),
    ('half_turn_rounding_by_noise', 'quat_tools/core/_rpy.py',
     'HALF_TURN_TIE = 1e-9', 'HALF_TURN_TIE = -1.0', CORE),
    ('gimbal_threshold_1e_12', 'quat_tools/core/_kernels.py', 'GIMBAL = 1e-13\n',
     'GIMBAL = 1e-12\n', CORE),
    ('canonical_sign_by_w_only', 'quat_tools/core/_algebra.py',
     'return np.where(lead < 0.0, -q, q)', 'return np.where(q[..., :1] < 0.0, -q, q)', CORE),
    ('norms_without_scaling', 'quat_tools/core/_algebra.py',
     'odd = ~((n2 > _PLAIN_SQUARES[0]) & (n2 < _PLAIN_SQUARES[1]))', 'odd = ~np.isfinite(n2)',
     CORE),
    ('tracker_norms_without_scaling', 'quat_tools/core/_samples.py',
     '    u = (c[0] / s, c[1] / s, c[2] / s, c[3] / s)', '    u, s = tuple(c), 1.0', CORE),
    ('complex_truncated', 'quat_tools/core/_algebra.py', "if kind in 'iuf':",
     "if kind in 'iufc':", CORE),
    ('no_nearest_rotation', 'quat_tools/core/_convert.py', '_REFINE_ABOVE = 1e-14',
     '_REFINE_ABOVE = 1.0', CORE),
    ('one_refinement_step_always', 'quat_tools/core/_convert.py',
     'more = np.flatnonzero(err > 1.5e-6) ', 'more = np.flatnonzero(err > 1.0) ', CORE),
    ('two_refinement_steps_at_most', 'quat_tools/core/_convert.py',
     'for _ in range(98):', 'for _ in range(0):', CORE),
    ('refinement_steps_by_the_batch', 'quat_tools/core/_convert.py',
     'more = np.flatnonzero(err > 1.5e-6) ', 'more = np.flatnonzero(err > 1.5e-6)\n'
     '    more = np.arange(len(err)) if len(more) else more ', CORE),
    ('streams_pass_bad_rows', 'quat_tools/core/_streams.py',
     '    if a.size == 0:\n        return', '    if True:\n        return', CORE),
    ('inverse_overflow_unchecked', 'quat_tools/core/_algebra.py',
     "    _check_finite(out, 'the inverse', q)\n", '\n', CORE),
    ('norm_tolerance_strict_per_sample', 'quat_tools/core/_samples.py',
     'abs(_sqrt(n2) - 1.0) > tol:', 'abs(_sqrt(n2) - 1.0) >= tol:', ENGINE + CORE),
    ('norm_tolerance_strict_in_rows', 'quat_tools/core/_samples.py',
     'np.abs(n - 1.0) <= tol', 'np.abs(n - 1.0) < tol', ENGINE + CORE),
    ('stale_at_the_threshold_is_a_jump', 'quat_tools/engine.py',
     'return back_s > threshold_s', 'return back_s >= threshold_s', ENGINE),
    ('zero_stamp_becomes_the_last_stamp', 'quat_tools/engine.py',
     '        if stamp_ns:\n            self.last[name] = stamp_ns',
     '        self.last[name] = stamp_ns', ENGINE),
    ('imu_gap_does_not_restart_dt', 'quat_tools/engine.py',
     '            if dt > 0.0:\n                self.reference = t_ns',
     '            if dt < 0.0:\n                self.reference = t_ns', ENGINE),
    ('dt_window_open_at_max', 'quat_tools/inputs.py', 'return (dt > 0.0) & (dt <= max_dt)',
     'return (dt > 0.0) & (dt < max_dt)', ENGINE),
    ('rep145_other_value', 'quat_tools/inputs.py', 'return covariance0 != -1.0',
     'return covariance0 >= 0.0', ENGINE),
    ('foreign_frame_accepted', 'quat_tools/inputs.py',
     "return frame_id in ('', body_frame)", 'return True', ENGINE),
    ('time_jump_threshold_may_be_zero', 'quat_tools/parameters.py',
     'bounds=Range(0.0, 1e9, low_open=True)', 'bounds=Range(0.0, 1e9)', ENGINE),
    ('imu_max_dt_range_7200', 'quat_tools/parameters.py',
     "'dt)', ENGINE, bounds=Range(0.0, 3600.0, low_open=True)",
     "'dt)', ENGINE, bounds=Range(0.0, 7200.0, low_open=True)", ENGINE),
    ('string_without_terminator', 'quat_tools/conversions.py',
     'start + n > len(raw) or raw[start + n - 1] != 0', 'start + n > len(raw)', ENGINE),
    ('quaternion_encoded_in_wxyz', 'quat_tools/conversions.py',
     '                       q[1], q[2], q[3], q[0])',
     '                       q[0], q[1], q[2], q[3])', ENGINE + BAGS),
    ('mcap_index_offsets_off', 'quat_tools/bag/writer.py',
     'self.index[cid].append((t, base + start[at[inside]] + off))',
     'self.index[cid].append((t, base + start[at[inside]]))', BAGS),
    ('process_ignores_publish_rpy', 'quat_tools/outputs.py',
     'on = [o for o in OUTPUTS if not o.switch or getattr(settings, o.switch)]',
     'on = list(OUTPUTS)', BAGS),
    ('process_matrix_column_major', 'quat_tools/outputs.py',
     'core.to_matrix(b.attitude[rows], assume_unit=True).reshape(-1, 9)',
     'core.to_matrix(b.attitude[rows], assume_unit=True).transpose(0, 2, 1).reshape(-1, 9)',
     BAGS),
    ('rejections_keep_their_messages', 'quat_tools/engine.py',
     '            del rejection\n', '            pass\n', ['test/test_flood.py']),
    ('frame_id_of_any_length', 'quat_tools/conversions.py', 'if n > MAX_FRAME_ID + 1:',
     'if n > 2**40:', ENGINE),
    ('matrix_count_checked_after_decoding', 'quat_tools/inputs.py',
     'conv.decode_float64_multiarray(raw, max_dims=2, size=9)',
     'conv.decode_float64_multiarray(raw)', ENGINE),
    ('blocks_by_count_only', 'quat_tools/bag/reading.py', '        if size >= READ_BYTES:',
     '        if size < 0:',
     ['test/test_failures.py::test_large_messages_are_processed_in_bounded_memory']),
    ('sigterm_kills_without_cleanup', 'quat_tools/attitude_tool.py',
     '    signal.signal(signal.SIGTERM, _on_sigterm)\n', '\n',
     ['test/test_failures.py::test_a_signal_during_process_removes_the_temporary_output']),
    ('write_errors_as_tracebacks', 'quat_tools/bag/processing.py',
     "if isinstance(exc, (OSError, sqlite3.Error)) or type(exc).__name__ == 'WriterError':",
     'if False:', ['test/test_failures.py::test_a_full_disk_is_one_line_and_leaves_nothing']),
    ('ned_base_mirrored', 'quat_tools/frames.py',
     'NED_TO_ENU = (0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0)',
     'NED_TO_ENU = (0.0, math.sqrt(0.5), -math.sqrt(0.5), 0.0)', FRAMES),
    ('bias_added_per_message', 'quat_tools/frames.py',
     'w = (value[0] - b[0], value[1] - b[1], value[2] - b[2])',
     'w = (value[0] + b[0], value[1] + b[1], value[2] + b[2])', FRAMES),
    ('bias_added_in_arrays', 'quat_tools/frames.py',
     'w = np.asarray(w, dtype=np.float64) - self.bias',
     'w = np.asarray(w, dtype=np.float64) + self.bias', FRAMES + ['test/test_batch.py']),
    ('mounting_not_inverted', 'quat_tools/frames.py',
     'core.multiply(self.c_body, core.conjugate(mount))', 'core.multiply(self.c_body, mount)',
     FRAMES),
    ('reset_keeps_the_tare', 'quat_tools/engine.py',
     'if self.tare_quaternion != IDENTITY:', 'if False:', FRAMES),
    ('node_warns_without_throttle', 'quat_tools/attitude_node.py', 'WARN_PERIOD_S = 1.0',
     'WARN_PERIOD_S = 0.0', ['test/test_node.py::test_warnings_are_throttled_with_a_count']),
    ('node_ignores_publish_rpy', 'quat_tools/attitude_node.py',
     '        self._policy = OutputPolicy(self._settings, self._policy.gate, '
     'self._policy.rates)\n'
     '        self.get_logger',
     '        self.get_logger',
     ['test/test_node_params.py::test_invalid_values_are_refused_and_valid_ones_take_effect']),
    ('rpy_restart_at_the_boundary', 'quat_tools/core/_tracker.py',
     'restart = dots < self._restart_dot', 'restart = dots <= self._restart_dot', RECORDINGS),
    ('rpy_restart_at_the_boundary_one_by_one', 'quat_tools/core/_tracker.py',
     'q[3] * p[3] < self._restart_dot)', 'q[3] * p[3] <= self._restart_dot)', RECORDINGS),
    ('rpy_restart_keeps_pitch_turns', 'quat_tools/core/_rpy.py',
     '            t -= np.where(since >= 0, t[np.maximum(since, 0)], 0.0)\n',
     '            pass\n', RECORDINGS),
    ('reset_clears_the_rpy_turns', 'quat_tools/engine.py',
     'self.tracker.reset(keep_turns=True)', 'self.tracker.reset()', RECORDINGS),
    ('tf_first_matching_transform', 'quat_tools/inputs.py', 'stamp, _, _, q = mine[-1]',
     'stamp, _, _, q = mine[0]', RECORDINGS),
    ('tf_repeats_a_stamp', 'quat_tools/outputs.py',
     'if self.stamp is not None and stamp_ns <= self.stamp:',
     'if self.stamp is not None and stamp_ns < self.stamp:', RECORDINGS),
    ('tf_rate_limit_exclusive', 'quat_tools/outputs.py',
     'now_ns - self.time < period_ns:', 'now_ns - self.time <= period_ns:', RECORDINGS),
    ('tf_not_again_after_a_jump', 'quat_tools/outputs.py',
     '            if lo in jumps:\n                policy.gate.reset()\n', '', RECORDINGS),
    ('imu_motion_keeps_the_bias', 'quat_tools/frames.py',
     'motion[..., 0:3] - self.bias', 'motion[..., 0:3]', RECORDINGS),
    ('metadata_counts_unchecked', 'quat_tools/bag/reading.py', '    if short:\n',
     '    if False:\n', RECORDINGS),
    ('qos_must_match', 'quat_tools/bag/reading.py',
     "    storages = getattr(reader.storage, 'storages', None)\n",
     '    storages = None\n', RECORDINGS),
    ('layers_reverse_ties', 'quat_tools/bag/writer.py',
     'order = np.lexsort((ranks, times))', 'order = np.lexsort((-ranks, times))', BAGS),
    ('plot_without_gaps', 'quat_tools/bag/plot.py', 'gaps = np.flatnonzero(dt > limit) + 1',
     'gaps = np.flatnonzero(dt > np.inf) + 1', RECORDINGS),
    ('vector_waits_at_an_equal_stamp', 'quat_tools/engine.py',
     '            if s > stamp:\n', '            if s >= stamp:\n',
     ['test/test_vector_timing.py']),
    ('vector_expires_at_the_timeout', 'quat_tools/engine.py',
     'now_ns - self.pending[0][2] > limit', 'now_ns - self.pending[0][2] >= limit',
     ['test/test_vector_timing.py']),
    # the same rules as arrays (VectorQueue.plan_rows / apply_rows, AttitudeHistory.extend_at)
    ('batch_vector_waits_at_an_equal_stamp', 'quat_tools/engine.py',
     "j = np.maximum(np.searchsorted(sample_stamps, q_stamps, side='left'),",
     "j = np.maximum(np.searchsorted(sample_stamps, q_stamps, side='right'),", TIMED),
    ('batch_vector_expires_at_the_timeout', 'quat_tools/engine.py',
     "np.searchsorted(times, q_arrived + limit, side='right')",
     "np.searchsorted(times, q_arrived + limit, side='left')", TIMED),
    ('batch_release_wins_a_tie_with_expiry', 'quat_tools/engine.py',
     'released = release < expiry', 'released = release <= expiry', TIMED),
    ('batch_too_old_at_the_oldest', 'quat_tools/engine.py', 'ok = oldest <= queried',
     'ok = oldest < queried', TIMED),
    ('batch_history_sees_the_future', 'quat_tools/core/_interp.py',
     "k = np.maximum(np.minimum(np.searchsorted(stamps, queried, side='right'), c) - 1, 0)",
     "k = np.maximum(np.searchsorted(stamps, queried, side='right') - 1, 0)", TIMED),
    ('batch_queue_without_bound', 'quat_tools/engine.py', 'if np.any(waiting >= MAX_QUEUED):',
     'if False:', TIMED),
    ('batch_history_unbounded_by_count', 'quat_tools/core/_interp.py',
     '                          count - self.max_samples - first)',
     '                          -first)', TIMED),
    # issue 30's list: each gives a wrong answer on which both paths agree (closed forms)
    ('capture_std_over_all_axes', 'quat_tools/frames.py',
     'mean, std = rates.mean(axis=0), rates.std(axis=0)',
     'mean, std = rates.mean(axis=0), rates.std()', CLOSED),
    ('imu_covariance_rotated_transposed', 'quat_tools/frames.py',
     'rotated = (m @ cov @ m.T)', 'rotated = (m.T @ cov @ m)', CLOSED),
    ('imu_acceleration_covariance_not_rotated', 'quat_tools/frames.py',
     '        for at in (3, 15):\n            cov = motion',
     '        for at in (3,):\n            cov = motion', CLOSED),
    ('imu_marker_rotated_away', 'quat_tools/frames.py',
     'given = (motion[..., at] != -1.0)[..., None]',
     'given = (motion[..., at] != -2.0)[..., None]', CLOSED),
    ('tare_untared_on_the_right', 'quat_tools/frames.py',
     'return core.multiply(core.conjugate(self.tare), q)',
     'return core.multiply(q, core.conjugate(self.tare))', CLOSED),
    ('base_rates_by_the_conjugate_in_arrays', 'quat_tools/frames.py',
     'turn = core.conjugate(self.right) if self.body else self.left',
     'turn = core.conjugate(self.right) if self.body else core.conjugate(self.left)',
     CLOSED),
    ('base_rates_by_the_conjugate_per_message', 'quat_tools/frames.py',
     'return rotate_vector(self._rc if self.body else self._l, w)',
     'return rotate_vector(self._rc if self.body else self._lc, w)', CLOSED),
    ('imu_other_layouts_without_motion', 'quat_tools/outputs.py',
     '        values[j] = conv.decode_imu_motion(picked[j])\n',
     '        pass\n', CLOSED),
    ('history_change_ignored', 'quat_tools/engine.py',
     '(settings.vector_timing, settings.attitude_history) != (\n'
     '                old.vector_timing, old.attitude_history)',
     '(settings.vector_timing,) != (\n                old.vector_timing,)', CLOSED),
    ('imu_decoded_in_part', 'quat_tools/conversions.py',
     '    values, _ = _doubles(raw, e, pos, IMU_DOUBLES)\n    x, y, z, w = values[:4]',
     '    values, _ = _doubles(raw, e, pos, 16)\n    x, y, z, w = values[:4]', TRUNCATED),
    ('imu_rows_decoded_in_part', 'quat_tools/conversions.py',
     'fits, stamps, values, _ = _stamped_rows(raws, IMU_DOUBLES)\n    return (fits, stamps, '
     'values[:, [3, 0, 1, 2]]',
     'fits, stamps, values, _ = _stamped_rows(raws, 16)\n    return (fits, stamps, '
     'values[:, [3, 0, 1, 2]]', TRUNCATED),
    # imu_mode fused (issue 25), and compare
    ('fused_max_acc_exclusive', 'quat_tools/inputs.py', 'return (norm > 0.0) & (norm <= max_acc)',
     'return (norm > 0.0) & (norm < max_acc)', FUSION),
    ('fused_zero_acc_taken', 'quat_tools/inputs.py', 'return (norm > 0.0) & (norm <= max_acc)',
     'return (norm >= 0.0) & (norm <= max_acc)', FUSION),
    ('fused_disturbance_inclusive_per_message', 'quat_tools/fusion.py',
     '- STANDARD_GRAVITY) > self.disturbance\n',
     '- STANDARD_GRAVITY) >= self.disturbance\n', FUSION),
    ('fused_disturbance_inclusive_in_rows', 'quat_tools/fusion.py',
     'int((np.abs(norms - STANDARD_GRAVITY) > self.disturbance).sum())',
     'int((np.abs(norms - STANDARD_GRAVITY) >= self.disturbance).sum())', FUSION),
    ('fused_declination_reversed', 'quat_tools/fusion.py',
     'self._turn = -self.declination if self.use_magnetometer else 0.0',
     'self._turn = self.declination if self.use_magnetometer else 0.0', FUSION),
    ('fused_rows_turned_by_the_delta_after', 'quat_tools/fusion.py',
     "delta = np.concatenate([[before], result['delta'][:-1]])",
     "delta = result['delta'] + 0.0 * before", FUSION),
    ('fused_no_yaw_zero_at_start', 'quat_tools/fusion.py',
     '            self.adopt(_qmul(_yaw_turn(-yaw), q))',
     '            self.adopt(_qmul(_yaw_turn(0.0 * yaw), q))', FUSION),
    ('fused_rates_unscaled', 'quat_tools/fusion.py',
     'g[0], g[1], g[2] = gyro[0] * scale, gyro[1] * scale, gyro[2] * scale',
     'g[0], g[1], g[2] = gyro[0], gyro[1], gyro[2]', FUSION),
    ('fused_rows_unscaled', 'quat_tools/fusion.py',
     'g = np.ascontiguousarray(gyro[k:] * scale[:, None])',
     'g = np.ascontiguousarray(gyro[k:] * 1.0)', FUSION),
    ('fused_field_ahead_inclusive_per_message', 'quat_tools/fusion.py',
     'if self._filter is None or (stamp and stamp > self._last):',
     'if self._filter is None or (stamp and stamp >= self._last):', FUSION),
    ('fused_field_ahead_inclusive_in_rows', 'quat_tools/fusion.py',
     'ahead = (stamps != 0) & (stamps > before)', 'ahead = (stamps != 0) & (stamps >= before)',
     FUSION),
    ('fused_fields_by_arrival_only', 'quat_tools/fusion.py',
     'if self._filter is None or (stamp and stamp > self._last):',
     'if self._filter is None:', FUSION),
    ('fused_imu_output_keeps_the_bias', 'quat_tools/outputs.py',
     '            motion[0:3] -= o.rate_bias\n', '            motion[0:3] -= 0.0\n', FUSION),
    ('fused_orientation_not_adopted', 'quat_tools/engine.py',
     '            tracker.set_attitude(value, assume_unit=True)\n            self._adopt()',
     '            tracker.set_attitude(value, assume_unit=True)', FUSION),
    # the covariance (issue 26)
    ('covariance_bias_term_transposed', 'quat_tools/covariance.py',
     'p01 = s * (a0 * a3 + a1 * a4 + a2 * a5)', 'p01 = s * (a0 * a1 + a3 * a4 + a6 * a7)',
     COVARIANCE),
    ('covariance_rows_bias_term_transposed', 'quat_tools/covariance.py',
     "'kij,klj->kil', a, a)", "'kji,kjl->kil', a, a)", COVARIANCE),
    ('covariance_input_rotated_transposed', 'quat_tools/frames.py',
     '        return m @ c @ m.T\n', '        return m.T @ c @ m\n', COVARIANCE),
    ('covariance_without_noise_growth', 'quat_tools/covariance.py',
     'd = self.noise * self.time + FLOOR', 'd = 0.0 * self.time + FLOOR', COVARIANCE),
    ('covariance_increment_resets', 'quat_tools/engine.py',
     '            tracker.apply_increment(value, assume_unit=True)\n            self._adopt()',
     '            tracker.apply_increment(value, assume_unit=True)\n            self._adopt()\n'
     '            if cov is not None:\n                cov.reset()', COVARIANCE),
    # output_convention ned_frd (issue 27)
    ('ned_yaw_reversed_per_message', 'quat_tools/frames.py',
     'return (rpy[0], -rpy[1], math.pi / 2 - rpy[2])',
     'return (rpy[0], -rpy[1], rpy[2] - math.pi / 2)', NED),
    ('ned_pitch_kept_in_rows', 'quat_tools/frames.py',
     'np.stack([rpy[..., 0], -rpy[..., 1], math.pi / 2 - rpy[..., 2]], axis=-1)',
     'np.stack([rpy[..., 0], rpy[..., 1], math.pi / 2 - rpy[..., 2]], axis=-1)', NED),
    ('ned_marker_turned', 'quat_tools/frames.py',
     "            given = (out[..., at] != -1.0)[..., None]          # REP 145's -1 stays",
     '            given = (out[..., at] != -2.0)[..., None]', NED),
    ('ned_tf_converted', 'quat_tools/outputs.py',
     '    w, x, y, z = o.attitude\n    q = (w, -x, -y, -z) if policy.reverse_tf',
     '    w, x, y, z = policy.out.attitude(o.attitude)\n    q = (w, -x, -y, -z) if '
     'policy.reverse_tf', NED),
    ('compare_inclination_with_x', 'quat_tools/bag/compare.py',
     'inclination = 2.0 * np.arccos(np.minimum(np.sqrt(ew * ew + ez * ez), 1.0))',
     'inclination = 2.0 * np.arccos(np.minimum(np.sqrt(ew * ew + e[:, 1] ** 2), 1.0))',
     COMPARE),
    ('compare_error_in_the_body_frame', 'quat_tools/bag/compare.py',
     '    e = core.multiply(q_est, core.conjugate(q_ref))\n    ew, ez',
     '    e = core.multiply(core.conjugate(q_ref), q_est)\n    ew, ez', COMPARE),
    # issue 24: every count in InputStats.count, each message one outcome
    ('rejection_not_counted', 'quat_tools/engine.py',
     '            self.rejected += 1\n', '            pass\n', ['test/test_batch.py']),
    ('released_vector_still_queued', 'quat_tools/engine.py',
     'self.stats.count(queued=-1, accepted=1)', 'self.stats.count(accepted=1)',
     ['test/test_batch.py']),
    # issue 27: a backlog expires no vector live; offline the bag time still does
    ('expiry_on_every_input', 'quat_tools/engine.py',
     'if self.vectors.pending and self.expire_on_input:', 'if self.vectors.pending:',
     ['test/test_vector_timing.py', 'test/test_node_vector_timing.py']),
    ('expiry_without_drain', 'quat_tools/attitude_node.py',
     'if not self._drain():', 'if False:',
     ['test/test_node_vector_timing.py::'
      'test_no_vector_lost_to_a_backlog_under_a_wait_set_executor']),
    # issue 27: mountings from /tf_static, both paths
    ('mounting_chain_order', 'quat_tools/frames.py',
     'q = q_link if q is None else hamilton(q_link, q)',
     'q = q_link if q is None else hamilton(q, q_link)', ['test/test_mounting_from_tf.py']),
    ('mounting_unknown_rows_plain', 'quat_tools/batch.py',
     'plain &= ~rows', 'pass', ['test/test_mounting_from_tf.py']),
    ('mounting_stamps_ordered', 'quat_tools/engine.py',
     "jumped = effect != 'mounting' and self._check_order(name, stamp)",
     'jumped = self._check_order(name, stamp)', ['test/test_mounting_from_tf.py']),
    ('mounting_change_accepted', 'quat_tools/frames.py',
     'if known[0] == parent and self.same(known[1], q):', 'if True:',
     ['test/test_mounting_from_tf.py']),
    ('mounting_identity_when_unknown', 'quat_tools/engine.py',
     'mounting = self.mountings.mounting(frame) if frame else None',
     'mounting = self.mountings.mounting(frame) or IDENTITY',
     ['test/test_mounting_from_tf.py']),
    # issue 35: what an independent mutation list found unpinned, and the new rules
    ('fused_row_bias_not_divided_by_the_scale', 'quat_tools/fusion.py',
     "self.row_bias[k:] = result['bias'] / scale[:, None]",
     "self.row_bias[k:] = result['bias']", FUSION),
    ('adopt_turned_by_plus_the_declination', 'quat_tools/fusion.py',
     "state['gyrQuat'] = np.array(_qmul(_yaw_turn(-self._turn), q), dtype=np.float64)",
     "state['gyrQuat'] = np.array(_qmul(_yaw_turn(self._turn), q), dtype=np.float64)", FUSION),
    ('batch_adopts_the_first_of_a_span', 'quat_tools/batch.py',
     'engine.fusion.adopt(tuple(engine.frames.untared(attitudes[-1]).tolist()))',
     'engine.fusion.adopt(tuple(engine.frames.untared(attitudes[0]).tolist()))', FUSION),
    ('keep_inputs_after_their_outputs', 'quat_tools/bag/processing.py',
     'after = np.concatenate([np.full(len(g.rank), -1) for g in inputs]',
     'after = np.concatenate([np.full(len(g.rank), 1 << 40) for g in inputs]',
     ['test/test_windows.py']),
    ('cluster_without_retries', 'quat_tools/bag/many.py', 'retries=RETRIES)', 'retries=0)',
     ['test/test_cluster.py']),
    ('drain_past_its_limit_judges_anyway', 'quat_tools/attitude_node.py',
     '                if not left:\n                    return False',
     '                if not left:\n                    return True',
     ['test/test_node_vector_timing.py::'
      'test_no_vector_lost_to_a_backlog_under_a_wait_set_executor']),
    ('imu_refused_sample_moves_the_reference', 'quat_tools/engine.py',
     '            self.gap = t_ns\n', '            self.reference = t_ns\n', ENGINE),
    ('imu_gap_never_confirmed', 'quat_tools/engine.py',
     '            if self.gap is not None:', '            if False:', ENGINE),
    ('fused_rate_not_refused', 'quat_tools/engine.py',
     '        problem = self.fusion.refusal(value[:3], dt)',
     '        problem = None', ENGINE),
    ('fused_rows_plain_whatever_the_rate', 'quat_tools/batch.py',
     'self.plain = self.plain & (np.abs(block.values[:, :3]) < PLAIN_GYRO).all(axis=1)',
     'pass', ENGINE),
    ('copied_motion_unchecked', 'quat_tools/inputs.py',
     '        if copied:\n            problem = motion_problem(',
     '        if False:\n            problem = motion_problem(', ENGINE),
    ('copied_motion_rows_unchecked', 'quat_tools/inputs.py',
     '            fits = fits & motion_fits & motion_rows_fit(motion, copied)',
     '            fits = fits & motion_fits', ENGINE),
    ('unused_rows_converted', 'quat_tools/batch.py',
     '        if not source.used(settings):\n            pass',
     '        if False:\n            pass', ENGINE),
    ('field_limit_inclusive', 'quat_tools/inputs.py',
     'if not math.hypot(*field) * 1e6 < FILTER_LIMIT:',
     'if not math.hypot(*field) * 1e6 <= FILTER_LIMIT:', ENGINE),
    ('smooth_refuses_static_transforms', 'quat_tools/bag/processing.py',
     "if name != 'imu' and source.moves(engine.settings)", "if name != 'imu'", FUSION),
    ('no_attitude_written_anyway', 'quat_tools/bag/processing.py',
     '    if not summary.attitudes:\n', '    if False:\n', ['test/test_no_attitude.py']),
    ('tf_static_read_without_mounting_from_tf', 'quat_tools/bag/reading.py',
     'if name is None or (settings is not None and not INPUTS[name].subscribed(settings)):',
     'if name is None:', ['test/test_no_attitude.py']),
    ('empty_window_written', 'quat_tools/bag/processing.py',
     '        if not kept:\n', '        if False:\n', ['test/test_no_attitude.py']),
]


def apply(copy, name, path, old, new):
    """Apply one mutation to the copy; raise if its original is not there exactly once."""
    file = copy / path
    text = file.read_text()
    if text.count(old) != 1:
        raise SystemExit(f'{name}: {old!r} occurs {text.count(old)} times in {path}')
    file.write_text(text.replace(old, new, 1))


def run(mutation):
    """Return (killed, seconds, last line of pytest) for one mutation (None: no change)."""
    name, path, old, new, tests = mutation
    with tempfile.TemporaryDirectory(prefix=f'mutant_{name}_') as tmp:
        copy = Path(tmp) / 'repo'
        shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns(
            '.venv', '.git', 'build', 'install', 'log', '__pycache__', '*.egg-info',
            '.pytest_cache', '.hypothesis'))
        if path is not None:
            apply(copy, name, path, old, new)
        env = dict(os.environ, PYTHONPATH=f'{copy}{os.pathsep}{copy / "test"}',
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONDONTWRITEBYTECODE='1')
        env.setdefault('ROS_DOMAIN_ID', '76')
        start = time.monotonic()
        proc = subprocess.run([sys.executable, '-m', 'pytest', '-x', '-q', '-p',
                               'no:cacheprovider', *tests], cwd=copy, env=env,
                              capture_output=True, text=True, timeout=1800)
        lines = [x for x in proc.stdout.splitlines() if x.strip()]
        return proc.returncode != 0, time.monotonic() - start, lines[-1] if lines else ''


def main(argv=None):
    """Run the mutations named (all by default); print a table and the score."""
    names = (argv if argv is not None else sys.argv[1:]) or [m[0] for m in MUTATIONS]
    chosen = [m for m in MUTATIONS if m[0] in names]
    # first the same tests on an unchanged copy: they must pass, or a kill means nothing
    for tests in sorted({tuple(m[4]) for m in chosen}):
        failed, seconds, last = run(('baseline', None, None, None, list(tests)))
        print(f"{'FAILING' if failed else 'passing'}  baseline {' '.join(tests)[:60]:<60} "
              f'{seconds:6.1f} s  {last}', flush=True)
        if failed:
            return 2
    killed = 0
    for mutation in chosen:
        dead, seconds, last = run(mutation)
        killed += dead
        print(f"{'killed ' if dead else 'SURVIVED'} {mutation[0]:<36} {seconds:6.1f} s  {last}",
              flush=True)
    print(f'score: {killed}/{len(chosen)} mutations killed')
    return 0 if killed == len(chosen) else 1


if __name__ == '__main__':
    raise SystemExit(main())
