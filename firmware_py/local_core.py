"""Portable core of the local ECU (runs unchanged on CPython and MicroPython).

The control law with error compensation (paper steps b-c), the safety gate (HOLD ->
DECAY -> PASSIVE envelope, magnitude and rate limits) and, in :class:`LocalCore`, the
whole local ECU step over plain frames: signal mapping, per-message freshness, the
pairing of a sensor frame with its cycle's target, the law and the gate. CPython's
:class:`~firmware_py.ecu.local.LocalEcu` runs the same :class:`LawCore` and
:class:`GateCore`; the golden test (``fourwics firmware build --micropython``) checks
that :class:`LocalCore` sends what ``LocalEcu`` sends.

Portable subset: no dataclasses, enums, f-strings or typing at runtime (type
comments only), only ``math``; times are integer ns, forces N, accelerations m/s^2.
A frame is a dict ``{"name", "ok", "counter", "signals"}``; a good frame with a
non-finite signal is handled as a bad one (the codec cannot produce one; NaN from a
corrupted source must not reach the law).
"""

import math

from fourwics_contract import CYCLE_MOD

try:  # noqa: SIM105 - only for the type comments; MicroPython has no typing (nor contextlib)
    from typing import Mapping, Optional  # noqa: F401, UP035
except ImportError:  # pragma: no cover
    pass

try:  # noqa: SIM105 - operator.mul: the fastest dot product in plain Python (map, no list)
    from operator import mul as _mul
except ImportError:  # pragma: no cover - a MicroPython build without operator
    def _mul(a, b):
        return a * b

ACTIVE = 0  # Mode signal values (DBC value table)
HOLD = 1
DECAY = 2
PASSIVE = 3
RUNNING = 2  # NodeState values
SAFE = 3
NS_PER_S = 1000000000


class LawCore:
    """Quarter-car controller ``[A|B]``, ``[C|D]`` row 0 plus the leaky error compensation."""

    def __init__(self, AB, CD0, n_states, comp_k, comp_leak, comp_max_N):
        # type: (tuple, tuple, int, float, float, float) -> None
        self.AB = AB
        self.CD0 = CD0
        self.n_states = n_states
        self.comp_k = comp_k  # comp_gain * sprung mass, N per m/s^2
        self.comp_leak = comp_leak
        self.comp_max_N = comp_max_N
        self.reset()

    def reset(self):
        # type: () -> None
        self.x = (0.0,) * self.n_states
        self.compensation_N = 0.0
        self.last_target = None  # type: Optional[float]

    def update(self, target, acc, unsprung_acc, defl, defl_rate):
        # type: (float, float, float, float, float) -> tuple
        """One round; returns ``(force request N, tracking error m/s^2)``."""
        z = self.x + (acc, unsprung_acc, defl, defl_rate, target)
        if not math.isfinite(acc + unsprung_acc + defl + defl_rate + target):
            raise ValueError("local layer input is not finite")
        last = self.last_target
        error = 0.0 if last is None else last - acc
        comp = self.comp_leak * self.compensation_N + self.comp_k * error
        lim = self.comp_max_N
        comp = lim if comp > lim else (-lim if comp < -lim else comp)
        self.compensation_N = comp
        self.x = tuple([sum(map(_mul, row, z)) for row in self.AB])
        force = sum(map(_mul, self.CD0, z)) + comp
        self.last_target = target
        return force, error


class GateCore:
    """HOLD / DECAY / PASSIVE envelope plus force and rate limits of one corner."""

    def __init__(self, hold_time_ns, decay_time_ns, exponential, force_limit_N,
                 force_rate_limit_N_per_s, nominal_cycle_ns):
        # type: (int, int, bool, float, float, int) -> None
        self.hold_time_ns = hold_time_ns
        self.decay_time_ns = decay_time_ns
        self.exponential = exponential
        self.force_limit_N = force_limit_N
        self.force_rate_limit_N_per_s = force_rate_limit_N_per_s
        self.nominal_cycle_ns = nominal_cycle_ns
        self.reset()

    def reset(self):
        # type: () -> None
        self.mode = ACTIVE
        self.force_N = 0.0
        self.last_ns = None  # type: Optional[int]
        self.target_lost_ns = None  # type: Optional[int]

    def envelope(self, since_lost_ns):
        # type: (int) -> float
        t = since_lost_ns - self.hold_time_ns
        if t <= 0:
            return 1.0
        if t >= self.decay_time_ns:
            return 0.0
        if not self.exponential:
            return 1.0 - t / self.decay_time_ns
        return math.exp(-5.0 * t / self.decay_time_ns)

    def update(self, target_valid, sensor_valid, request_N, now_ns):
        # type: (bool, bool, float, int) -> tuple
        """One cycle; returns ``(mode, force N, limited)``."""
        if self.last_ns is not None and now_ns < self.last_ns:
            raise ValueError("time went backwards")
        dt_ns = self.nominal_cycle_ns if self.last_ns is None else now_ns - self.last_ns
        self.last_ns = now_ns
        if target_valid:
            self.target_lost_ns = None
        elif self.target_lost_ns is None:
            self.target_lost_ns = now_ns
        if not sensor_valid:
            self.mode = PASSIVE
            self.force_N = 0.0
            return PASSIVE, 0.0, False
        env = 1.0
        if self.target_lost_ns is None:
            mode = ACTIVE
        else:
            since = now_ns - self.target_lost_ns
            env = self.envelope(since)
            if since < self.hold_time_ns:
                mode = HOLD
            elif since < self.hold_time_ns + self.decay_time_ns:
                mode = DECAY
            else:
                mode = PASSIVE
        if mode == PASSIVE:
            self.mode = mode
            self.force_N = 0.0
            return mode, 0.0, False
        finite = math.isfinite(request_N)
        request = request_N if finite else 0.0
        limited = not finite
        fmax = self.force_limit_N
        clamped = min(max(request, -fmax), fmax)
        limited = limited or clamped != request
        wanted = clamped * env
        step = self.force_rate_limit_N_per_s * dt_ns / NS_PER_S
        last = self.force_N
        force = min(max(wanted, last - step), last + step)
        force = min(max(force, -fmax), fmax)
        if mode == DECAY:  # monotone: towards zero from the last force, never past it
            force = min(max(force, min(last, 0.0)), max(last, 0.0))
        limited = limited or (force != wanted and mode == ACTIVE)
        self.mode = mode
        self.force_N = force
        return mode, force, limited


def finite_signals(signals):
    # type: (Mapping) -> bool
    values = signals.values()
    # a NaN or an infinity among the values makes their sum NaN or infinite, so a finite
    # sum (one C loop) proves them all finite; otherwise each value is judged
    return math.isfinite(sum(values)) or all(math.isfinite(v) for v in values)


class Health:
    """Freshness of one received message: stale after ``timeout_ns`` without a good frame,
    invalid also after ``max_bad`` bad frames in a row."""

    def __init__(self, timeout_ns, max_bad):
        # type: (int, int) -> None
        self.timeout_ns = timeout_ns
        self.max_bad = max_bad
        self.reset()

    def reset(self):
        # type: () -> None
        self.last_good = None  # type: Optional[dict]
        self.last_good_ns = None  # type: Optional[int]
        self.consecutive_bad = 0

    def update(self, frame, now_ns):
        # type: (dict, int) -> None
        if frame["ok"]:
            self.last_good = frame
            self.last_good_ns = now_ns
            self.consecutive_bad = 0
        else:
            self.consecutive_bad += 1

    def valid(self, now_ns):
        # type: (int) -> bool
        return (self.last_good_ns is not None and now_ns - self.last_good_ns <= self.timeout_ns
                and self.consecutive_bad < self.max_bad)

    def value(self, signal):
        # type: (str) -> float
        return 0.0 if self.last_good is None else float(self.last_good["signals"][signal])


class LocalCore:
    """The local ECU of one corner over plain frames (see the module doc); ``config`` is
    the dict :func:`hil.deploy.micropython.portable_config` writes. Logical execution
    time as :class:`~firmware_py.ecu.local.LocalEcu`: a cycle's frames come at its
    instant, an empty step at the give-up instant gives a waiting cycle up."""

    def __init__(self, config):
        # type: (dict) -> None
        self.wheel = config["wheel"]
        self.period_ns = config["period_ns"]
        self.give_up_ns = config["give_up_ns"]
        law = config["law"]
        self.law = LawCore(tuple([tuple(r) for r in law["AB"]]), tuple(law["CD0"]),
                           law["n_states"], law["comp_k"], law["comp_leak"], law["comp_max_N"])
        g = config["gate"]
        self.gate = GateCore(g["hold_time_ns"], g["decay_time_ns"], g["exponential"],
                             g["force_limit_N"], g["force_rate_limit_N_per_s"],
                             g["nominal_cycle_ns"])
        self.health = {}
        for name, timeout in config["health_timeout_ns"].items():
            self.health[name] = Health(timeout, config["max_consecutive_bad"])
        w = self.wheel
        self.sensor_msg = "WheelSensor_" + w
        self.cmd_msg = "LocalCmd_" + w
        self.report_msg = "LocalReport_" + w
        self.inputs = (self.sensor_msg, "CenterTargetsZ", "CenterTargetsY")
        self.reset()

    def reset(self):
        # type: () -> None
        for h in self.health.values():
            h.reset()
        self.law.reset()
        self.gate.reset()
        self.open_ns = None  # type: Optional[int]
        self.done_ns = -1
        self.state = 0
        self.limited = False

    def _have(self, name, t_ns):
        # type: (str, int) -> bool
        return self.health[name].last_good_ns == t_ns

    def deadline_ns(self):
        # type: () -> Optional[int]
        return None if self.open_ns is None else self.open_ns + self.give_up_ns

    def flush(self, now_ns):
        # type: (int) -> list
        t = self.open_ns
        if t is None:
            return []
        self.open_ns = None
        self.done_ns = t
        sensor = self.health[self.sensor_msg].last_good
        if sensor is not None and self._have(self.sensor_msg, t):
            return self._run(sensor, t)
        if self.health[self.sensor_msg].valid(t):
            return []
        self.gate.update(False, False, 0.0, t)
        self.state = SAFE
        return [self._cmd(0.0, PASSIVE, 0, 0, (t // self.period_ns) % CYCLE_MOD)]

    def step(self, rx, now_ns):
        # type: (list, int) -> list
        """Handle the frames received since the last step; the ``[name, signals]`` to send."""
        tx = []
        for d in rx:
            h = self.health.get(d["name"])
            if h is None:
                continue
            if d["ok"] and not finite_signals(d["signals"]):
                d = {"name": d["name"], "ok": False, "counter": None, "signals": {}}
            if d["name"] not in self.inputs:
                h.update(d, now_ns)
                continue
            t = now_ns if d["ok"] else now_ns - now_ns % self.period_ns
            if t <= self.done_ns or (self.open_ns is not None and t < self.open_ns):
                continue
            if self.open_ns is not None and t > self.open_ns:
                tx += self.flush(now_ns)
            h.update(d, t)
            if not d["ok"] and d["name"] != self.sensor_msg:
                continue
            self.open_ns = t
            if self._have(self.inputs[0], t) and self._have(self.inputs[1], t) and \
                    self._have(self.inputs[2], t):
                self.open_ns = None
                self.done_ns = t
                sensor = self.health[self.sensor_msg].last_good
                if sensor is not None:
                    tx += self._run(sensor, t)
        deadline = self.deadline_ns()
        if not rx and deadline is not None and now_ns >= deadline:
            tx += self.flush(now_ns)
        return tx

    def _run(self, sensor, t_ns):
        # type: (dict, int) -> list
        h = self.health
        cycle = int(sensor["signals"]["CycleIndex"])
        tz = h["CenterTargetsZ"]
        w = self.wheel
        s = sensor["signals"]
        acc = float(s["SprungAcc"])
        force, error = self.law.update(tz.value("AccZ_" + w), acc, float(s["UnsprungAcc"]),
                                       float(s["SuspDefl"]), float(s["SuspDeflRate"]))
        mode, force, limited = self.gate.update(tz.valid(t_ns), True, force, t_ns)
        self.limited = limited  # Status Faults bit 3 (as LocalEcu)
        target_counter = tz.last_good["counter"] if tz.last_good is not None else 0
        target_counter = target_counter or 0
        self.state = SAFE if mode == PASSIVE else RUNNING
        report = {"TargetCounter": target_counter, "ActualAccZ": acc,
                  "ActualAccY": float(s["SprungAccY"]), "TrackingError": error,
                  "CycleIndex": cycle}
        return [[self.report_msg, report],
                self._cmd(force, mode, sensor["counter"] or 0, target_counter, cycle)]

    def _cmd(self, force, mode, sensor_counter, target_counter, cycle):
        # type: (float, int, int, int, int) -> list
        return [self.cmd_msg, {"ForceCmd": force, "TargetCounter": target_counter,
                               "SensorCounter": sensor_counter, "Mode": mode,
                               "CycleIndex": cycle}]
