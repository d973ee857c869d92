"""Fault injection: a schedule of sensor, rotor and disturbance faults.

A fault is one line, ``KIND start=S [duration=D] [key=value ...]`` (times in
seconds of simulated time; no duration: until the end):

=================  ===========================================  ==========================
kind               effect                                       keys
=================  ===========================================  ==========================
``dropout``        the sensor publishes nothing                 ``sensor``
``noise_burst``    its noise is multiplied by ``scale``         ``sensor``, ``scale``
``nan``            its values are NaN                           ``sensor``
``inf``            its values are +Inf                          ``sensor``
``stuck``          it repeats the sample it gave at ``start``   ``sensor``
``delay``          its messages leave ``delay`` s late          ``sensor``, ``delay``
``rotor_loss``     rotor lift (and drag) x ``effectiveness``    ``rotor``, ``effectiveness``
``dead_rotor``     the rotor gives nothing                      ``rotor``
``gust``           external force [N, world] / torque [N m]     ``fx fy fz tx ty tz``
=================  ===========================================  ==========================

``sensor`` is ``imu``, ``sonar`` or ``odom``. Example: ``rotor_loss start=10
rotor=2 effectiveness=0.8`` (rotor 2 at -20 % thrust from t = 10 s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .config import ConfigError

SENSORS = ("imu", "sonar", "odom")
KINDS = {
    "dropout": {"sensor"}, "noise_burst": {"sensor", "scale"}, "nan": {"sensor"}, "inf": {"sensor"},
    "stuck": {"sensor"}, "delay": {"sensor", "delay"}, "rotor_loss": {"rotor", "effectiveness"},
    "dead_rotor": {"rotor"}, "gust": {"fx", "fy", "fz", "tx", "ty", "tz"},
}
OPTIONAL = {"gust": {"fx", "fy", "fz", "tx", "ty", "tz"}}


@dataclass(frozen=True)
class Fault:
    kind: str
    start: float
    duration: float
    args: dict = field(default_factory=dict)

    def active(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration

    def __str__(self) -> str:
        extra = " ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.args.items())
        dur = "" if math.isinf(self.duration) else f" duration={self.duration:g}"
        return f"{self.kind} start={self.start:g}{dur} {extra}".strip()


def parse_fault(text: str, rotors: int = 4) -> Fault:
    """Parse one fault line; a ConfigError says what is wrong with it."""
    words = text.split()
    if not words:
        raise ConfigError("empty fault (expected 'KIND start=S [duration=D] key=value ...')")
    kind, pairs = words[0], words[1:]
    if kind not in KINDS:
        raise ConfigError(f"fault '{text}': unknown kind '{kind}' (expected one of {', '.join(KINDS)})")
    values = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise ConfigError(f"fault '{text}': '{pair}' is not key=value")
        values[key] = value
    allowed = KINDS[kind] | {"start", "duration"}
    unknown = set(values) - allowed
    if unknown:
        raise ConfigError(f"fault '{text}': unknown key(s) {sorted(unknown)} for '{kind}' (expected {sorted(allowed)})")
    missing = KINDS[kind] - set(values) - OPTIONAL.get(kind, set())
    if "start" not in values or missing:
        raise ConfigError(f"fault '{text}': missing {sorted(missing | ({'start'} - set(values)))}")

    def number(key, low=-math.inf, high=math.inf):
        try:
            v = float(values[key])
        except ValueError:
            raise ConfigError(f"fault '{text}': {key}={values[key]} is not a number") from None
        if not (low <= v <= high) or math.isnan(v):
            raise ConfigError(f"fault '{text}': {key}={values[key]} outside [{low:g}, {high:g}]")
        return v
    start = number("start", 0.0, 1e6)
    duration = number("duration", 0.0, math.inf) if "duration" in values else math.inf
    args: dict = {}
    if "sensor" in KINDS[kind]:
        if values["sensor"] not in SENSORS:
            raise ConfigError(f"fault '{text}': sensor={values['sensor']} (expected one of {', '.join(SENSORS)})")
        args["sensor"] = values["sensor"]
    if "rotor" in KINDS[kind]:
        r = number("rotor", 1, rotors)
        if not r.is_integer():
            raise ConfigError(f"fault '{text}': rotor={values['rotor']} is not a rotor number 1 to {rotors}")
        args["rotor"] = int(r)
    if kind == "noise_burst":
        args["scale"] = number("scale", 0.0, 1e4)
    if kind == "delay":
        args["delay"] = number("delay", 0.0, 10.0)
    if kind == "rotor_loss":
        args["effectiveness"] = number("effectiveness", 0.0, 1.0)
    if kind == "gust":
        for key in ("fx", "fy", "fz", "tx", "ty", "tz"):
            args[key] = number(key, -1e3, 1e3) if key in values else 0.0
    return Fault(kind, start, duration, args)


class FaultSchedule:
    def __init__(self, faults=(), rotors: int = 4):
        self.rotors = rotors
        self.faults: list[Fault] = [f if isinstance(f, Fault) else parse_fault(f, rotors) for f in faults]

    def add(self, fault: Fault | str) -> Fault:
        fault = fault if isinstance(fault, Fault) else parse_fault(fault, self.rotors)
        self.faults.append(fault)
        return fault

    def sensor(self, sensor: str, t: float) -> list[Fault]:
        return [f for f in self.faults if f.args.get("sensor") == sensor and f.active(t)]

    def rotor_effectiveness(self, t: float) -> np.ndarray:
        scale = np.ones(self.rotors)
        for f in self.faults:
            if f.active(t) and f.kind in ("rotor_loss", "dead_rotor"):
                scale[f.args["rotor"] - 1] *= f.args.get("effectiveness", 0.0)
        return scale

    def wrench(self, t: float) -> np.ndarray:
        w = np.zeros(6)
        for f in self.faults:
            if f.active(t) and f.kind == "gust":
                w += [f.args[k] for k in ("fx", "fy", "fz", "tx", "ty", "tz")]
        return w
