"""The executor: streams a plan to a backend, watches it, stops safely, resumes.

A timed loop at 100 Hz (pressures at 50 Hz) on a swappable clock, on its own thread (at
real-time priority with memory locked when :attr:`ExecConfig.realtime` and the host allow);
telemetry lines and state files are written by a :class:`vine_plan.exec.writer.Writer`
thread, off the loop; the calling thread waits and takes SIGINT and SIGTERM as operator
stops. Before the first period the backend gets the whole stream
(:meth:`Backend.start_motion`: in EPOS2 IPM the drives are sent the first PVT records and
keep the timing from there). Every period it sends the setpoints, lets the backend
advance, reads feedback and runs the checks of :mod:`vine_plan.exec.watch` (operator stop,
drive faults, NMT state, heartbeats, position feedback age, SYNC periods or IPM buffer, I/O
node age, true following error, pressure tracking, duration watchdog). The first violation
ends the run in its status at that very period: quick stop on all axes, pressures held or
vented by policy, then the drives must confirm the stop (:meth:`Backend.confirm_stop`)
before the state is saved and the caller may close. Any exception inside the loop
quick-stops the same way (status ``aborted_by_error``) and is re-raised. At the end, the
goal tolerance must be met within a settling time and the axes seen at rest. The drill
``host-stall`` freezes the loop for its :attr:`~vine_plan.exec.result.Drill.stall_ms`.

After each segment the state is saved atomically, progress counted against the original
plan (its id and segment index); with a tip measurement source and ``closed_loop``, the
residual error at each segment end is corrected through forward and inverse kinematics (a
short extra move, and an offset kept for the rest of the plan), up to a maximum. After a
stop, :meth:`Executor.resume` re-times the rest of the plan from the measured positions with
ruckig (:mod:`vine_plan.exec.resume`); motion restarts only when it is called.
The outcome types are in :mod:`vine_plan.exec.result`, the tolerances in :mod:`vine_plan.exec.config`.
"""

from __future__ import annotations

import gc
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.exec.backend import STANDSTILL_SAMPLES, Backend, RealClock
from vine_plan.exec.closed_loop import correction
from vine_plan.exec.config import ExecConfig
from vine_plan.exec.result import Drill, InjectedException, RunResult, RunStatus
from vine_plan.exec.resume import interrupted_segment, plan_id, retime_rest, state_mismatch
from vine_plan.exec.state import STATE_PERIOD_S, save_state, state_at
from vine_plan.exec.telemetry import Telemetry
from vine_plan.exec.watch import Watch
from vine_plan.exec.writer import Writer, realtime, realtime_end
from vine_plan.models.kinematics import TipState
from vine_plan.plan import Plan
from vine_plan.plan.check import check_streamable
from vine_plan.planning.timing import MOTOR_DT
from vine_plan.robot.spec import AXES, RobotSpec
from vine_plan.units import KPA, MM


@dataclass
class _Stop:
    plan: Plan
    tick: int
    segment: int


@dataclass
class _Progress:
    """Where a stream is (for a stop from any place, exceptions included)."""

    plan: Plan
    res: RunResult
    tick: int = 0
    seg: int = 0
    k: int = 0
    elapsed: float = 0.0
    fb: object = None
    done: bool = False
    max_fe: float = 0.0
    extra: list = field(default_factory=list)


class Executor:
    """Runs plans on a backend."""

    def __init__(
        self,
        robot: RobotSpec,
        backend: Backend,
        config: ExecConfig | None = None,
        clock=None,
        log: str | None = None,
        state_path: str | None = None,
    ) -> None:
        self.robot = robot
        self.backend = backend
        self.cfg = config or ExecConfig()
        self.clock = clock or RealClock()
        self.log = Telemetry(log)
        self.state_path = state_path
        self.stop_requested = False
        self._stopped: _Stop | None = None
        self.injections: list[Drill] = []
        self.tip_source = None
        """Optional callable returning (t, tip (3,), zeta) for closed loop; default: the backend's tracker."""
        self._planned_end: TipState | None = None
        self.on_tick = None
        """Optional callback ``on_tick(done, total)`` (progress bars)."""
        self.true_at_segment_end: list[TipState] = []
        """The backend's true pose after each segment (and its correction), where it knows it."""
        self.plan_id = ""
        """The id of the original plan whose progress the state file records."""
        self.segment_offset = 0
        """The original plan's index of the running plan's first segment (after resumes)."""
        self.writer: Writer | None = None
        """While streaming: the thread that writes telemetry and state files off the loop."""
        self.realtime_state: dict = {}
        """What :func:`vine_plan.exec.writer.realtime` did for the last stream."""

    # ------------------------------------------------------------------ checks
    def validate(self, plan: Plan, measured) -> list[str]:
        """Why a plan whose streamed setpoints were checked (:func:`check_streamable`) must still not
        run from the measured positions (empty when it may)."""
        out = []
        tol = self.cfg.start_tolerance_mm * MM * self.robot.counts_per_m
        diff = np.abs(np.asarray(measured) - plan.motor_counts[0])
        if np.any(diff > tol):
            k = int(np.argmax(diff / tol))
            out.append(
                f"the measured start differs from the plan's start on axis {AXES[k]} by "
                f"{diff[k] / self.robot.counts_per_m[k] / MM:.3f} mm (tolerance {self.cfg.start_tolerance_mm} mm)"
            )
        return out

    # ------------------------------------------------------------------ run
    def run(self, plan: Plan, *, original_id: str | None = None, segment_offset: int = 0) -> RunResult:
        """Run a plan to its end or to the first violation. A resumed rest of a plan names the
        original plan (``original_id``) and the original index of its first segment."""
        self.plan_id = original_id if original_id is not None else plan_id(plan)
        self.segment_offset = segment_offset
        check_streamable(self.robot, plan)  # before the backend connects: no drive is enabled for a bad plan
        if self.cfg.closed_loop and self.backend.drive_timed:
            raise InvalidInputError(
                "closed-loop corrections need --drive-mode position: in IPM the drives hold the next "
                "motion before a segment's end is measured"
            )
        measured = self.backend.connect()
        problems = self.validate(plan, measured)
        reason = state_mismatch(self.robot, self.state_path, measured, self.cfg.start_tolerance_mm, self.backend)
        if reason:
            problems.append(reason)
        if problems:
            res = RunResult(RunStatus.INVALID_PLAN, "; ".join(problems), measured_counts=[int(c) for c in measured])
            self.log.write({"type": "summary", **res.summary()})
            return res
        return self._loop(plan)

    def resume(self) -> RunResult:
        """After a stop: re-time the rest of the plan from the measured positions and run it."""
        if self._stopped is None:
            raise InvalidInputError("nothing to resume: the last run did not stop")
        st = self._stopped
        fb = self.backend.read()  # stopped: the positions hold through the fault reset
        rest = retime_rest(self.robot, st.plan, st.tick, fb.counts)
        check_streamable(self.robot, rest)  # before the drives are enabled again
        self.backend.fault_reset()
        self.segment_offset += interrupted_segment(st.plan, st.tick)
        self._stopped = None
        self.stop_requested = False
        self.log.write({"type": "event", "event": "resume", "from_tick": st.tick, "segment": self.segment_offset})
        return self._loop(rest)

    def _loop(self, plan: Plan) -> RunResult:
        """Stream ``plan`` on its own thread (real-time where allowed), with telemetry and state
        written by another; this thread waits and takes SIGINT/SIGTERM as operator stops."""
        # a cyclic garbage collection can stall a Python loop for tens of milliseconds: freeze the
        # objects that exist and keep the collector off while streaming (re-enabled afterwards)
        gc.collect()
        gc.freeze()
        was_enabled = gc.isenabled()
        gc.disable()
        switch = sys.getswitchinterval()
        sys.setswitchinterval(0.0005)  # the loop waits at most this long for the interpreter lock
        old = self._install_signals()
        pr = _Progress(plan, RunResult(RunStatus.SUCCEEDED, planned_duration_s=plan.duration_s))
        self.writer = self.log.writer = Writer()
        out: dict = {}
        stream = threading.Thread(target=self._stream_thread, args=(pr, out), name="vine-plan-stream")
        try:
            stream.start()
            while stream.is_alive():
                stream.join(0.05)
            if "error" in out:
                raise out["error"]
            return out["result"]
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)
            sys.setswitchinterval(switch)
            writer, self.writer, self.log.writer = self.writer, None, None
            writer.close()
            if was_enabled:
                gc.enable()
            gc.unfreeze()

    def _stream_thread(self, pr: _Progress, out: dict) -> None:
        self.realtime_state = realtime(self.cfg.realtime)
        try:
            if self.cfg.realtime:
                self.log.write({"type": "event", "event": "realtime", **self.realtime_state})
            out["result"] = self._stream(pr)
        except BaseException as e:  # noqa: BLE001 - re-raised by _loop in the caller's thread
            if not pr.done:
                self._stop_on_error(pr, e)
                try:
                    e.run_result = pr.res  # how the run ended, for a caller that reports it
                except AttributeError:
                    pass
            out["error"] = e
        finally:
            realtime_end(self.realtime_state)

    def _install_signals(self) -> dict:
        """SIGINT and SIGTERM become operator stops while streaming (the old handlers are returned)."""
        old = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                old[sig] = signal.getsignal(sig)
                signal.signal(sig, self._on_signal)
            except ValueError:  # not in the main thread: operator stop via stop_requested
                old.pop(sig, None)
        return old

    def _on_signal(self, signum, frame) -> None:  # Ctrl-C or SIGTERM is an operator stop
        self.stop_requested = True

    def _stream(self, pr: _Progress) -> RunResult:
        plan, res = pr.plan, pr.res
        robot, be, cfg = self.robot, self.backend, self.cfg
        counts = plan.motor_counts
        n = len(counts)
        seg_end = [round((s.t_start_s + s.duration_s) / MOTOR_DT) for s in plan.segments]
        channels = plan.pressure_channels
        offset = np.zeros(5, dtype=np.int64)
        injections = sorted((Drill.of(d) for d in self.injections), key=lambda d: d.at_s)
        self.injections = []  # consumed: a resume does not repeat them
        be.start_motion(counts)
        t0 = self.clock.now()
        last, stall_s = t0, 0.0
        limit = plan.duration_s * 1.1 + 0.5
        fb0 = be.read()
        watch = Watch(robot, be, cfg, plan, counts[0], 0.0, fb0.pressures_pa)
        self._save(plan, pr.seg, fb0.counts, "running", 0.0)  # from the first tick: a crash leaves a state
        next_save = time.monotonic() + STATE_PERIOD_S  # wall time: a crash is a wall-clock event
        tol = watch.tolerances(fb0, cfg.goal_tolerance_mm)
        self.log.write({"type": "event", "event": "tolerances", "t_s": 0.0, **tol})  # for `log plot`
        extra = pr.extra  # inserted correction setpoints
        pending_truth = False
        rounds = 0
        self.true_at_segment_end = []
        while pr.k < n or extra:
            if pending_truth and not extra and cfg.closed_loop and 0 < rounds < cfg.correction_rounds:
                corr = self._correction(plan, pr.seg - 1, be.read(), pr.elapsed)  # another round, same segment end
                if isinstance(corr, str):
                    return self._abort(pr, RunStatus.PATH_TOLERANCE_VIOLATED, corr, "")
                if corr is not None:
                    extra.extend(corr[1])
                    limit += len(corr[1]) * MOTOR_DT * 1.1
                    offset = offset + corr[0]
                    res.corrections.append(corr[2])
                    rounds += 1
                    continue
                rounds = 0
            if pending_truth and not extra:
                self._record_truth()
                pending_truth = False
            target_t = t0 + pr.tick * MOTOR_DT
            self.clock.sleep_until(target_t)
            now = self.clock.now()
            res.longest_loop_gap_ms = max(res.longest_loop_gap_ms, (now - last) * 1e3)
            last = now
            late_ms = (now - target_t) * 1e3
            res.lateness_ms.append(late_ms)
            if late_ms > cfg.late_threshold_ms:
                res.late_ticks += 1
            elapsed = pr.elapsed = self.clock.now() - t0
            while injections and injections[0].at_s <= elapsed:
                drill = injections.pop(0)
                fault = drill.fault
                self.log.write({"type": "event", "event": "inject", "fault": fault, "t_s": round(elapsed, 4)})
                if fault == "operator-stop":
                    self.stop_requested = True
                elif fault == "exception":
                    raise InjectedException(f"drill: internal exception injected at {elapsed:.2f} s")
                elif fault == "host-stall":  # the loop freezes once this period is sent
                    stall_s += drill.stall_ms / 1e3
                else:
                    be.inject(fault)
            k = pr.k
            if extra:
                sp = extra.pop(0)
                pk = None
            else:
                sp = counts[k] + offset
                pk = k // 2 if k % 2 == 0 and k // 2 < len(plan.pressure_t_s) else None
            pressures = None if pk is None else {ch: float(plan.pressure_pa[pk, j]) for j, ch in enumerate(channels)}
            watch.sent(elapsed, sp, pressures)
            be.write(sp, pressures)
            be.advance(MOTOR_DT)
            fb = pr.fb = be.read()
            # the time of this feedback (a drill or a stall since the tick began moved it on)
            status, why, axis, err = watch.check(self.clock.now() - t0, fb, self.stop_requested, limit)
            pr.max_fe = max(pr.max_fe, float(np.max(np.abs(err))) / MM)
            rec = {
                "type": "tick",
                "t": round(elapsed, 5),
                "k": pr.tick,
                "late_ms": round(late_ms, 4),
                "cmd": [int(v) for v in sp],
                "meas": [int(v) for v in fb.counts],
                "ferr_mm": [round(float(v) / MM, 5) for v in err],
                "status": fb.status,
                "p_meas_kpa": {c: round(v / KPA, 4) for c, v in fb.pressures_pa.items()},
            }
            if pressures:
                rec["p_cmd_kpa"] = {c: round(v / KPA, 4) for c, v in pressures.items()}
            if status is not None:
                rec["event"] = status.value
            self.log.write(rec)
            if status is not None:
                return self._abort(pr, status, why, axis)
            if time.monotonic() >= next_save:  # and at a bounded interval, by the writer thread
                self._save(plan, pr.seg, fb.counts, "running", elapsed)
                next_save = time.monotonic() + STATE_PERIOD_S
            pr.tick += 1
            if stall_s:  # after this period's setpoints went out, as a host that stalls mid-stream
                self.clock.sleep_until(self.clock.now() + stall_s)
                stall_s = 0.0
            if self.on_tick is not None:
                self.on_tick(k, n)
            if extra:
                continue
            if pr.seg < len(seg_end) and k == seg_end[pr.seg]:
                self._segment_done(plan, pr.seg, fb.counts, elapsed)
                if cfg.closed_loop and plan.segments[pr.seg].duration_s > 0:
                    corr = self._correction(plan, pr.seg, fb, elapsed)
                    if isinstance(corr, str):
                        pr.seg += 1
                        return self._abort(pr, RunStatus.PATH_TOLERANCE_VIOLATED, corr, "")
                    if corr is not None:
                        extra.extend(corr[1])
                        limit += len(corr[1]) * MOTOR_DT * 1.1  # the watchdog allows for corrections
                        offset = offset + corr[0]
                        res.corrections.append(corr[2])
                        rounds = 1
                pending_truth = True
                pr.seg += 1
            pr.k += 1
        if pending_truth:
            self._record_truth()
        return self._settle(pr, counts[-1] + offset, t0)

    def _record_truth(self) -> None:
        truth = self.backend.true_state()
        if truth is not None:
            self.true_at_segment_end.append(truth)

    def _settle(self, pr: _Progress, goal, t0: float) -> RunResult:
        """After the last setpoint: meet the goal tolerance, then see every axis at rest."""
        be, cfg, res = self.backend, self.cfg, pr.res
        cpm = self.robot.counts_per_m
        gtol = cfg.goal_tolerance_mm * MM * cpm
        settle_ticks = round(cfg.settle_s / MOTOR_DT)
        fb = be.read()
        for _ in range(settle_ticks + 1):
            fb = pr.fb = be.read()
            if self.stop_requested:
                return self._abort(pr, RunStatus.STOPPED_BY_OPERATOR, "operator stop", "")
            if np.all(np.abs(goal - fb.counts) <= gtol):
                break
            self.clock.sleep_until(t0 + pr.tick * MOTOR_DT)
            be.write(goal, None)
            be.advance(MOTOR_DT)
            pr.tick += 1
        else:
            i = int(np.argmax(np.abs(goal - fb.counts) / gtol))
            why = (
                f"axis {AXES[i]} ended {abs(goal[i] - fb.counts[i]) / cpm[i] / MM:.3f} mm from its goal "
                f"(tolerance {cfg.goal_tolerance_mm} mm)"
            )
            pr.k = len(pr.plan.motor_counts) - 1
            pr.seg = len(pr.plan.segments)
            return self._abort(pr, RunStatus.GOAL_TOLERANCE_VIOLATED, why, AXES[i])
        be.end_motion()  # the drives hold the goal; feedback goes on without setpoints
        # standstill at the goal: positions unchanged over several samples (holding, nothing sent)
        still, last = 0, fb.counts
        for _ in range(4 * STANDSTILL_SAMPLES):
            if still >= STANDSTILL_SAMPLES:
                break
            self.clock.sleep_until(t0 + pr.tick * MOTOR_DT)
            be.advance(MOTOR_DT)
            pr.tick += 1
            fb = be.read()
            still = still + 1 if (fb.counts == last).all() else 0
            last = fb.counts
        res.standstill_confirmed = still >= STANDSTILL_SAMPLES
        res.drives = dict(zip(AXES, fb.status, strict=True))
        res.t_s = self.clock.now() - t0
        res.tick = pr.tick
        res.max_following_error_mm = pr.max_fe
        self._save(pr.plan, len(pr.plan.segments), fb.counts, RunStatus.SUCCEEDED.value, res.t_s)
        pr.done = True
        self._finish(res, fb)
        return res

    def _abort(self, pr: _Progress, status: RunStatus, why: str, axis: str) -> RunResult:
        """Quick stop, pressures by policy, the drives' confirmation, the state, the summary."""
        plan, res, be = pr.plan, pr.res, self.backend
        be.quick_stop()
        fb = pr.fb if pr.fb is not None else be.read()
        if self.cfg.pressure_policy == "vent":
            be.set_pressures({ch: 0.0 for ch in plan.pressure_channels if ch != "body"})
        else:
            be.set_pressures(dict(fb.pressures_pa))
        res.status, res.reason, res.axis = status, why, axis
        res.t_s, res.tick, res.segment = pr.elapsed, pr.tick, pr.seg
        res.segment_kind = plan.segments[pr.seg].kind if pr.seg < len(plan.segments) else ""
        res.max_following_error_mm = pr.max_fe
        self._stopped = _Stop(plan, min(pr.k, len(plan.motor_counts) - 1), pr.seg)
        self.log.write(
            {
                "type": "event",
                "event": "quick_stop",
                "status": status.value,
                "reason": why,
                "t_s": round(pr.elapsed, 4),
                "tick": pr.tick,
                "segment": pr.seg,
            }
        )
        report = be.confirm_stop(self.cfg.stop_timeout_s)
        res.drives, res.standstill_confirmed = dict(report.drives), bool(report.standstill_confirmed)
        fb = be.read()
        self.log.write(
            {
                "type": "event",
                "event": "stop_confirmed" if report.standstill_confirmed else "stop_not_confirmed",
                "drives": res.drives,
                "escalated": bool(report.escalated),
                "meas": [int(v) for v in fb.counts],
                "t_s": round(pr.elapsed, 4),
            }
        )
        self._save(plan, pr.seg, fb.counts, status.value, pr.elapsed)
        pr.done = True
        self._finish(res, fb)
        return res

    def _stop_on_error(self, pr: _Progress, exc: BaseException) -> None:
        """An exception inside the stream: stop as for a violation (best effort), then the caller re-raises."""
        why = f"{type(exc).__name__}: {exc}"
        try:
            self._abort(pr, RunStatus.ABORTED_BY_ERROR, why, "")
        except Exception as again:  # noqa: BLE001 - any failure of the stop must not mask the original
            self.log.write({"type": "event", "event": "stop_failed", "reason": f"{type(again).__name__}: {again}"})
            try:
                self.backend.quick_stop()
            except Exception:  # noqa: BLE001 - best effort, the original exception propagates
                pass

    def _finish(self, res: RunResult, fb) -> None:
        res.timing = dict(self.backend.timing())
        if res.timing:  # a backend on real time (CANopen): whether the loop had real-time scheduling
            res.timing["realtime"] = dict(self.realtime_state)
        res.measured_counts = [int(c) for c in fb.counts]
        res.duration_s = res.t_s
        true = self.backend.true_state()
        if true is not None and res.succeeded and self._planned_end is not None:
            res.final_tip_error_mm = float(np.linalg.norm(true.tip_m - self._planned_end.tip_m)) / MM
        self.log.write({"type": "summary", **res.summary()})

    def _segment_done(self, plan: Plan, seg: int, counts, t: float) -> None:
        s = plan.segments[seg]
        self._planned_end = s.end.state
        self._save(plan, seg + 1, counts, "running", t)
        self.log.write(
            {
                "type": "event",
                "event": "segment_done",
                "segment": seg,
                "original_segment": self.segment_offset + seg,
                "kind": s.kind,
                **({"step": s.step.index, "step_kind": s.step.kind} if s.step else {}),
                "t_s": round(t, 4),
            }
        )

    def _save(self, plan: Plan, completed: int, counts, status: str, t: float) -> None:
        """The state at ``counts`` (written by the writer thread while streaming; see :meth:`_save_now`)."""
        if not self.state_path:
            return
        args = (plan, completed, np.array(counts, dtype=np.int64), status, t, self.segment_offset + completed)
        args += (self.backend.twin_truth(), self.backend.home_reference)  # a twin's truth at the same instant
        if self.writer is not None:
            self.writer.submit(self._save_now, *args)
        else:
            self._save_now(*args)

    def _save_now(self, plan: Plan, completed: int, counts, status: str, t: float, done: int, twin, homing) -> None:
        """See :func:`vine_plan.exec.state.state_at`; ``done`` segments of the original plan."""
        rec = state_at(self.robot, plan, completed, counts, done, status, t, self.plan_id, twin, homing)
        save_state(self.state_path, rec)

    def _correction(self, plan: Plan, seg: int, fb, t: float):
        """Closed-loop correction at a segment end, at run time ``t`` [s] (see
        :func:`vine_plan.exec.closed_loop.correction`)."""
        meas = self.tip_source() if self.tip_source else self.backend.measure_tip()
        out = correction(self.robot, self.cfg.correction_threshold_mm, self.cfg.max_correction_mm, plan, seg, fb, meas)
        if isinstance(out, tuple):
            self.log.write({"type": "event", "event": "correction", "t_s": round(t, 4), **out[2]})
        return out
