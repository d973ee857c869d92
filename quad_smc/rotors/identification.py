"""Rotor identification: k_i from thrust vs speed, alpha_i from power vs speed.

Least squares through the origin on ``F = k w^2`` and ``P = alpha w^3``
(``P`` is the shaft power ``Q w``; electrical power also holds motor and ESC
losses, so pass ``efficiency`` when it is known). The result is written as a
ROS parameter file whose ``model.k`` / ``model.alpha`` the controller loads as
its rotor model.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quad_sim.config import ConfigError, Param, read_param_file, read_text, validate
from quad_sim.vehicle import ROTORS, RotorSet

MODEL_SCHEMA = (
    Param("model.k", "float[]", None, "identified lift coefficient per rotor [N s^2/rad^2]",
          low=0.0, high=1.0, length=ROTORS, low_open=True),
    Param("model.alpha", "float[]", None, "identified drag-torque coefficient per rotor [N m s^2/rad^2]",
          low=0.0, high=1.0, length=ROTORS, low_open=True),
    Param("model.throttle_curve", "float[]", [], "speed vs throttle per rotor, c0 c1 c2 of w = c0 + c1 u + "
          "c2 u^2 for each (quad_smc.rotors.esc_curves); empty: none identified", low=-1e6, high=1e6),
)


@dataclass(frozen=True)
class Fit:
    """Least-squares fit y = c x^n through the origin."""

    coefficient: float
    stderr: float
    r2: float
    samples: int


def fit_through_origin(x: np.ndarray, y: np.ndarray) -> Fit:
    x, y = np.asarray(x, float), np.asarray(y, float)
    n = x.size
    c = float(x @ y / (x @ x))
    resid = y - c * x
    dof = max(n - 1, 1)
    stderr = float(np.sqrt((resid @ resid) / dof / (x @ x)))
    ss_tot = float(((y - y.mean()) ** 2).sum())
    r2 = float(1.0 - (resid @ resid) / ss_tot) if ss_tot > 0 else 1.0
    return Fit(c, stderr, r2, n)


def fit_rotor(speed: np.ndarray, thrust: np.ndarray, power: np.ndarray, efficiency: float = 1.0):
    """(k fit, alpha fit) for one rotor from speed [rad/s], thrust [N] and power [W]."""
    speed = np.asarray(speed, float)
    return (fit_through_origin(speed ** 2, thrust),
            fit_through_origin(speed ** 3, np.asarray(power, float) * efficiency))


def load_rotor_model(path: str | Path) -> RotorSet:
    """Read ``model.k`` and ``model.alpha`` from an identified-coefficients file."""
    pf = read_param_file(path, ["attitude_controller", "simulator"])
    values = {k: v for k, v in pf.values.items() if k.startswith("model.")}
    v = validate(MODEL_SCHEMA, values, pf.where)
    return RotorSet(np.array(v["model.k"]), np.array(v["model.alpha"]))


# ------------------------------------------------------------ thrust-stand logs

SPEED_COLUMNS = {"speed_rad_s": 1.0, "speed_rpm": 2.0 * np.pi / 60.0}
THRUST_COLUMNS = {"thrust_n": 1.0, "thrust_kgf": 9.80665, "thrust_g": 9.80665e-3}
MIN_SAMPLES = 5


@dataclass
class RotorFit:
    rotor: int
    k: Fit
    alpha: Fit
    speed: np.ndarray
    thrust: np.ndarray
    power: np.ndarray

    def as_dict(self) -> dict:
        return {"rotor": self.rotor, "k": self.k.coefficient, "k_stderr": self.k.stderr, "k_r2": self.k.r2,
                "alpha": self.alpha.coefficient, "alpha_stderr": self.alpha.stderr, "alpha_r2": self.alpha.r2,
                "samples": self.k.samples}


def read_stand_csv(path: str | Path, rotors: int = ROTORS) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Samples per rotor from a thrust-stand CSV: ``rotor,speed_rad_s,thrust_n,power_w`` (or rpm, kgf, g).

    Every problem raises ConfigError naming the file, the line and what is wrong.
    """
    import csv

    path = Path(path)
    text = read_text(path, "a thrust-stand CSV log")
    rows = list(csv.reader(text.splitlines()))
    if not rows or not any(cell.strip() for cell in rows[0]):
        raise ConfigError(f"{path}: the file is empty (expected a header 'rotor,speed_rad_s,thrust_n,power_w')")
    header = [c.strip().lower() for c in rows[0]]

    def column(options: dict | tuple, what: str) -> tuple[int, float]:
        for name in options:
            if name in header:
                return header.index(name), (options[name] if isinstance(options, dict) else 1.0)
        raise ConfigError(f"{path}:1: missing column for {what}: expected one of {', '.join(options)} "
                          f"(header has {', '.join(header)})")
    i_rotor, _ = column(("rotor",), "the rotor number")
    i_speed, speed_scale = column(SPEED_COLUMNS, "the rotor speed")
    i_thrust, thrust_scale = column(THRUST_COLUMNS, "the thrust")
    i_power, _ = column(("power_w",), "the power")
    samples: dict[int, list] = {}
    for line, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            continue
        if len(row) < len(header):
            raise ConfigError(f"{path}:{line}: expected {len(header)} values, got {len(row)}")
        try:
            rotor = int(row[i_rotor])
        except ValueError:
            raise ConfigError(f"{path}:{line}: rotor '{row[i_rotor].strip()}' is not a whole number") from None
        if not 1 <= rotor <= rotors:
            raise ConfigError(f"{path}:{line}: rotor {rotor} is outside the vehicle (rotors 1 to {rotors})")
        values = []
        for idx, name in ((i_speed, header[i_speed]), (i_thrust, header[i_thrust]), (i_power, "power_w")):
            try:
                v = float(row[idx])
            except ValueError:
                raise ConfigError(f"{path}:{line}: {name} '{row[idx].strip()}' is not a number") from None
            if not np.isfinite(v):
                raise ConfigError(f"{path}:{line}: {name} {row[idx].strip()} is not finite")
            values.append(v)
        if values[0] <= 0:
            raise ConfigError(f"{path}:{line}: {header[i_speed]} {values[0]:g} must be positive")
        samples.setdefault(rotor, []).append((values[0] * speed_scale, values[1] * thrust_scale, values[2]))
    if not samples:
        raise ConfigError(f"{path}: no samples after the header")
    for rotor in range(1, rotors + 1):
        n = len(samples.get(rotor, []))
        if n < MIN_SAMPLES:
            raise ConfigError(f"{path}: rotor {rotor} has {n} samples; at least {MIN_SAMPLES} are needed for a fit")
    return {r: tuple(np.array(c) for c in zip(*s)) for r, s in sorted(samples.items())}


def identify(samples: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]], efficiency: float = 1.0) -> list[RotorFit]:
    out = []
    for rotor, (speed, thrust, power) in sorted(samples.items()):
        k, alpha = fit_rotor(speed, thrust, power, efficiency)
        out.append(RotorFit(rotor, k, alpha, speed, thrust, power))
    return out


def model_yaml(fits: list[RotorFit], source: str, power: str = "shaft", throttle_curves=None) -> str:
    """The identified coefficients as a ROS parameter file the controller (and the simulator) load; with
    ``throttle_curves`` ((4, 3), from a stand log with a throttle column) each rotor's speed-vs-throttle."""
    import yaml

    lines = [f"# Rotor coefficients identified by quad_smc from {source}",
             f"# (least squares through the origin: F = k w^2, P = alpha w^3; {power} power).",
             "# attitude_controller: model_file: <this file>  (mixer model)",
             "# simulator:           truth_file: <this file>  (simulate these rotors)"]
    for f in fits:
        lines.append(f"# rotor {f.rotor}: k = {f.k.coefficient:.6e} +- {f.k.stderr:.1e} (R^2 {f.k.r2:.5f}), "
                     f"alpha = {f.alpha.coefficient:.6e} +- {f.alpha.stderr:.1e} (R^2 {f.alpha.r2:.5f}), "
                     f"{f.k.samples} samples")
    model = {"k": [f.k.coefficient for f in fits], "alpha": [f.alpha.coefficient for f in fits]}
    if throttle_curves is not None:
        lines.append("# throttle_curve: w = c0 + c1 u + c2 u^2 per rotor (c0, c1, c2 each), u the ESC throttle 0..1")
        model["throttle_curve"] = [float(c) for row in throttle_curves for c in row]
    body = {"/**": {"ros__parameters": {"model": model}}}
    return "\n".join(lines) + "\n" + yaml.safe_dump(body)


def plot_fits(fits: list[RotorFit], out: Path, title: str = "") -> list[Path]:
    """Thrust and power against speed with the fitted curves (the paper's Figs. 4 and 5)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for key, ylabel, fname, fig_no in (("thrust", "thrust [N]", "identification_thrust.png", 4),
                                       ("power", "power [W]", "identification_power.png", 5)):
        fig, ax = plt.subplots(figsize=(8, 4.5))
        for f in fits:
            y = f.thrust if key == "thrust" else f.power
            fit = f.k if key == "thrust" else f.alpha
            w = np.linspace(0, f.speed.max() * 1.05, 200)
            curve = fit.coefficient * w ** (2 if key == "thrust" else 3)
            line, = ax.plot(w, curve, lw=1.5,
                            label=f"rotor {f.rotor}: {'k' if key == 'thrust' else 'alpha'} = "
                                  f"{fit.coefficient:.4e} (R^2 {fit.r2:.4f})")
            ax.plot(f.speed, y, ".", ms=3, color=line.get_color(), alpha=0.5)
        ax.set_xlabel("rotor speed [rad/s]")
        ax.set_ylabel(ylabel)
        ax.set_title(f"{'Lift force' if key == 'thrust' else 'Power'} against rotor speed, dots: samples, lines: "
                     f"fit (paper Fig. {fig_no}){' - ' + title if title else ''}", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=110)
        plt.close(fig)
        paths.append(out / fname)
    return paths


# ------------------------------------------------------------ in-flight asymmetry

def asymmetry(vehicle, k: np.ndarray) -> np.ndarray:
    """Roll- and pitch-pair lift asymmetry of rotor set ``k`` relative to nominal, (2,).

    ``sum y_i (k_i - k) / (l k)`` and ``-sum x_i (k_i - k) / (l k)``: for the "+"
    frame ``(k_2 - k_4) / k`` and ``(k_3 - k_1) / k``.
    """
    k0, arm = vehicle.nominal.k, vehicle.arm_length
    dk = (np.asarray(k, float) - k0) / k0
    return np.array([vehicle.positions[:, 1] @ dk, -vehicle.positions[:, 0] @ dk]) / arm


def asymmetry_from_integrals(vehicle, integral: np.ndarray) -> np.ndarray:
    """The same, estimated in hover from the converged offset-cancellation terms (roll, pitch [rad/s^2]).

    In hover each rotor turns at about ``w_h^2 = m g / (4 k)``, so the unknown torque
    ``I a`` that the integral cancels is ``sum y_i dk_i w_h^2``: the asymmetry is
    ``-4 I a / (l m g)``.
    """
    i_xy = vehicle.inertia[:2]
    return -4.0 * i_xy * np.asarray(integral, float)[:2] / (vehicle.arm_length * vehicle.mass * vehicle.gravity)


def stand_log(vehicle, rotors: RotorSet, seed: int = 0, dt: float = 0.002, **overrides) -> str:
    """A CSV log (rotor,speed_rad_s,thrust_n,power_w) from the simulator's thrust stand, offline."""
    from quad_sim.test_stand import STAND_SCHEMA, TestStand

    params = {**validate(STAND_SCHEMA, {}), **overrides}
    stand = TestStand(vehicle, rotors, params, np.random.default_rng(seed))
    lines = ["rotor,speed_rad_s,thrust_n,power_w"]
    while not stand.done:
        for s in stand.advance(dt):
            lines.append(f"{s.rotor},{s.speed:.4f},{s.thrust:.6f},{s.power:.5f}")
    return "\n".join(lines) + "\n"
