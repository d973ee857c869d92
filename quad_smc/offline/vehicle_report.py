"""`quad-smc vehicle FILE`: what a builder wants to know of a vehicle file before it flies.

Hover speed, thrust-to-weight and hover power per rotor set; the control authority per axis at hover (the
largest torque the rotors give while the total thrust still carries the weight); and the attitude offset a
conventional SMC settles to on each rotor set, flown offline (the batched core, the same code as
`quad-smc compare`), beside the offset-cancellation SMC's.
"""
from __future__ import annotations

import numpy as np

from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import Vehicle

from .simulation import Scenario, run


def hover(vehicle: Vehicle, k: np.ndarray, alpha: np.ndarray) -> dict:
    """Each rotor carrying a quarter of the weight: its speed [rad/s], and the shaft power P = alpha w^3."""
    w = np.sqrt(vehicle.mass * vehicle.gravity / (4 * np.asarray(k)))
    return {"hover_speed_rad_s": w.tolist(), "hover_speed_share_of_max": float(w.max() / vehicle.rotor_speed_max),
            "hover_power_w": float(np.sum(np.asarray(alpha) * w ** 3)),
            "thrust_to_weight": float(np.sum(k) * vehicle.rotor_speed_max ** 2 / (vehicle.mass * vehicle.gravity))}


def authority(vehicle: Vehicle) -> dict:
    """Per axis at hover (nominal rotors): each rotor's thrust may move by the smaller of its margins up
    (to rotor_speed_max) and down (to rotor_speed_min) while the sum stays at the weight; the torque that
    gives [N m], and the angular acceleration [rad/s^2]."""
    k, kappa = vehicle.nominal.k[0], vehicle.nominal.alpha[0] / vehicle.nominal.k[0]
    t_hover = vehicle.mass * vehicle.gravity / 4
    margin = min(k * vehicle.rotor_speed_max ** 2 - t_hover, t_hover - k * vehicle.rotor_speed_min ** 2)
    margin = max(margin, 0.0)
    pos = vehicle.positions
    torques = (float(np.abs(pos[:, 1]).sum() * margin), float(np.abs(pos[:, 0]).sum() * margin),
               float(4 * kappa * margin))
    return {axis: {"torque_nm": tq, "acceleration_rad_s2": tq / float(i)}
            for axis, tq, i in zip(("roll", "pitch", "yaw"), torques, vehicle.inertia)}


def smc_offsets(vehicle: Vehicle, gains: dict, duration: float = 20.0, seed: int = 0) -> dict:
    """Mean roll and pitch errors [deg] over 5 s .. ``duration`` of a hover at 1 m, per rotor set, for the
    conventional SMC and the offset-cancellation SMC: every set in one batch per law."""
    sets = {"nominal": vehicle.nominal, **vehicle.rotor_sets}
    k = np.array([s.k for s in sets.values()])
    alpha = np.array([s.alpha for s in sets.values()])
    out = {name: {} for name in sets}
    for law in ("smc", "smc_oc"):
        scn = Scenario(vehicle, gains, law, truth_k=k, truth_alpha=alpha, batch=len(sets), duration=duration,
                       seed=seed, sensors=load_sensor_config())
        for name, r in zip(sets, run(scn).results):
            out[name][law] = {"roll_mean_deg": r["roll_mean_deg"], "pitch_mean_deg": r["pitch_mean_deg"],
                              "stable": r["stable"]}
    return out


def report(vehicle: Vehicle, gains: dict, fly: bool = True) -> dict:
    sets = {"nominal": vehicle.nominal, **vehicle.rotor_sets}
    return {"vehicle": vehicle.name, "source": vehicle.source, "frame": vehicle.frame, "mass_kg": vehicle.mass,
            "weight_n": vehicle.mass * vehicle.gravity,
            "rotor_sets": {name: hover(vehicle, s.k, s.alpha) for name, s in sets.items()},
            "authority_at_hover": authority(vehicle),
            "offsets": smc_offsets(vehicle, gains) if fly else None}


def print_report(r: dict) -> None:
    print(f"vehicle '{r['vehicle']}' ({r['source']}): {r['frame']} frame, {r['mass_kg']:g} kg, "
          f"weight {r['weight_n']:.4g} N")
    print("| rotor set | hover speed per rotor [rad/s] | of max | thrust/weight | hover power [W] |")
    print("|---|---|---|---|---|")
    for name, h in r["rotor_sets"].items():
        print(f"| {name} | {', '.join(f'{w:.1f}' for w in h['hover_speed_rad_s'])} | "
              f"{h['hover_speed_share_of_max']:.0%} | {h['thrust_to_weight']:.2f} | {h['hover_power_w']:.4g} |")
    print("control authority at hover (nominal rotors, thrust held at the weight):")
    for axis, a in r["authority_at_hover"].items():
        print(f"  {axis:<5} {a['torque_nm']:.4g} N m, {a['acceleration_rad_s2']:.4g} rad/s^2")
    if r["offsets"]:
        print("hover at 1 m offline, mean error 5-20 s [deg] (roll / pitch):")
        for name, laws in r["offsets"].items():
            text = "; ".join(f"{law} {v['roll_mean_deg']:+.3f} / {v['pitch_mean_deg']:+.3f}"
                             + ("" if v["stable"] else " UNSTABLE") for law, v in laws.items())
            print(f"  {name:<13} {text}")
