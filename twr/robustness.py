"""Robustness benchmark of the TWR engine: rigs and targets it was not tuned on.

The engine's defaults were developed on three synthesised harvesting conditions and the
nominal rig file. This benchmark measures it on what a lab meets instead:

* **rig variants** (:func:`rig_variants`): rig files derived from a base rig file with
  the payload (200-900 kg, inertia of a uniform block of matching size), its centre of
  gravity (up to 0.25 m off centre, 0.1-0.9 m high), the valve bandwidth (60-150 Hz),
  the seal friction (x0.5-x3), the oil's bulk modulus (0.7-1.6 GPa), the accelerometer
  noise (x1-x4) and the first platform mode (30-45 Hz) drawn in a seeded Latin
  hypercube, plus the two variants the engine was first seen to fail on (a heavy, slow
  rig and a light, soft one). Each is written as a commented rig file
  (``shakerlab replicate --rig FILE`` reproduces a case) and checked for a stable inner
  loop before it is used;
* **targets** (:func:`target_family`): the synthesised conditions of thesis Table 3.2 at
  other seeds and lengths (60-300 s), and designed hard cases: one axis dominant by
  10-20x (vertical, lateral, longitudinal: thesis ch. 7.1.4), near-pure heave, shocks
  with a crest factor above 8, narrow-band tones at the rig's oil-column modes, and
  rotation-dominant motion;
* per case (:func:`run_case`): the reachability check (refused cases are listed with
  their reason, nothing is played), identification, the iteration with the engine's
  defaults, the **measurement floor** of every DOF measured independently of the engine
  (the best drive played twice more with fresh sensor noise: the RMS of the
  difference over the target's, over sqrt 2), the tolerance per DOF (0.05, or 1.5 x
  the floor where the floor exceeds 0.033), plays to that tolerance, the first play's
  and the final worst DOF, the largest growth of the worst DOF over the best so far,
  the **model error** of the engine's corrections (per play, the part of the response's
  change that the model did not predict, :attr:`Replication.model_error`; its median
  over the plays, worst channel: how well the model knows the rig where the iteration
  moves it), and the **classic-TWR baseline** on the same identification (per-line SVD
  pseudo-inverse of the sensor-space FRF, fixed gain 0.5, no model update, no
  divergence guard: thesis eq. 7.1-7.2 as the thesis used them), and **where the
  final worst DOF's error lies**: the PSD band holding most of its error energy, beside
  the share of the target that band holds (:meth:`Indicators.error_location`): most of
  the error in a band with almost none of the target is motion the rig makes of its own
  (or the model's mismatch there), not target left unmatched; and for the first play the
  worst DOF's error counted over such bands alone (:meth:`Indicators.off_target_error`).

Every play of a case has fresh sensor noise (:class:`~shakerlab.simulator.SimulatorBackend`
``noise="fresh"``), as on a real rig: an engine cannot fit the noise of a repeated play.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import ShakerlabError
from shakerlab.kinematics import DOF_NAMES
from shakerlab.twr.indicators import OFF_TARGET_SHARE
from shakerlab.twr.twin import MAX_RESIDUAL as MAX_TWIN_RESIDUAL
from shakerlab.windows import half_cosine_window

if TYPE_CHECKING:
    from shakerlab.rig import Rig
    from shakerlab.signals import TimeHistory

__all__ = [
    "RigVariant",
    "TargetCase",
    "bench_robustness",
    "classic_options",
    "designed_target",
    "floor_tolerance",
    "make_variant",
    "rig_variants",
    "run_case",
    "target_family",
]

FloatArray = NDArray[np.float64]

#: parameter -> (low, high, "lin" | "log"): the variation a lab meets (issue 13).
VARIATION: dict[str, tuple[float, float, str]] = {
    "payload_mass": (200.0, 900.0, "lin"),          # kg
    "cog_offset": (0.0, 0.25, "lin"),               # m, horizontal distance from the centre
    "cog_height": (0.1, 0.9, "lin"),                # m above the platform's top surface
    "valve_bandwidth": (60.0, 150.0, "lin"),        # Hz
    "friction_scale": (0.5, 3.0, "log"),            # x the base rig's seal friction
    "bulk_modulus": (0.7e9, 1.6e9, "lin"),          # Pa
    "noise_scale": (1.0, 4.0, "log"),               # x the base rig's sensor noise density
    "first_mode": (30.0, 45.0, "lin"),              # Hz
}

#: The two rigs of the issue on which the engine first failed.
NAMED_VARIANTS: dict[str, dict[str, float]] = {
    "heavy-slow": {"payload_mass": 706.0, "cog_offset": 0.2, "cog_height": 0.78, "valve_bandwidth": 70.0,
                   "friction_scale": 350.0 / 150.0, "bulk_modulus": 0.9e9, "noise_scale": 1.0,
                   "first_mode": 38.52},
    "light-soft": {"payload_mass": 250.0, "cog_offset": 0.0, "cog_height": 0.25, "valve_bandwidth": 150.0,
                   "friction_scale": 1.0, "bulk_modulus": 0.7e9, "noise_scale": 1.0, "first_mode": 38.52},
}

#: Density of the uniform block that stands for a payload, kg/m^3 (the base rig's 500 kg
#: block of 1 x 1 x 0.5 m).
PAYLOAD_DENSITY = 1000.0


# --------------------------------------------------------------------------- rig variants
@dataclass(frozen=True)
class RigVariant:
    """A rig file derived from a base rig file.

    Attributes:
        name: the variant's rig name.
        rig: the loaded rig.
        path: the rig file written for it.
        params: the drawn parameters (:data:`VARIATION` keys).
    """

    name: str
    rig: Rig
    path: Path
    params: dict[str, float]

    def describe(self) -> str:
        p = self.params
        return (f"{p['payload_mass']:.0f} kg, CoG {p['cog_offset']:.2f} m off / {p['cog_height']:.2f} m high, "
                f"valve {p['valve_bandwidth']:.0f} Hz, friction x{p['friction_scale']:.2f}, "
                f"oil {p['bulk_modulus'] / 1e9:.2f} GPa, noise x{p['noise_scale']:.1f}, "
                f"mode {p['first_mode']:.1f} Hz")


def _block_inertia(mass: float, height: float) -> FloatArray:
    """Inertia (kg m^2) about its centre of a square block of ``mass`` at :data:`PAYLOAD_DENSITY`."""
    side = math.sqrt(mass / (PAYLOAD_DENSITY * height))
    ixx = mass * (side**2 + height**2) / 12.0
    return np.diag([ixx, ixx, mass * side**2 / 6.0])


def make_variant(base: Path, params: dict[str, float], out: Path, name: str, *, angle: float = 0.0) -> RigVariant:
    """Write and load a variant of the rig file ``base`` (comments kept, changes commented).

    Args:
        base: the base rig file.
        params: values for every :data:`VARIATION` key.
        out: folder for the variant file.
        name: the variant's rig name (file ``out/name.toml``).
        angle: direction of the horizontal CoG offset, rad from +x.
    """
    import tomlkit

    from shakerlab import rig as rigfile
    from shakerlab.rig import load

    base_rig = load(base)
    doc = tomlkit.parse(base.read_text(encoding="utf-8"))
    m = float(params["payload_mass"])
    h = 2.0 * float(params["cog_height"])          # the block stands on the platform
    off = float(params["cog_offset"])
    cog = [round(off * math.cos(angle), 4), round(off * math.sin(angle), 4), round(params["cog_height"], 4)]
    inertia = _block_inertia(m, h)
    fs = float(params["friction_scale"])
    changes = {
        "payload.mass": f"{m:.1f} kg",
        "payload.cog": cog,
        "payload.inertia": [[round(float(v), 3) for v in row] for row in inertia],
        "valve.bandwidth": f"{params['valve_bandwidth']:.1f} Hz",
        "cylinder.coulomb_friction": f"{base_rig.cylinder.coulomb_friction * fs:.1f} N",
        "cylinder.static_friction": f"{base_rig.cylinder.static_friction * fs:.1f} N",
        "hydraulics.bulk_modulus": f"{params['bulk_modulus'] / 1e9:.3f} GPa",
        "sensors.noise_density": float(f"{base_rig.sensors.noise_density * params['noise_scale']:.4g}"),
        "platform.first_mode_frequency": f"{params['first_mode']:.2f} Hz",
        "rig.name": name,
    }
    for key, value in changes.items():
        section, item = key.split(".")
        doc[section][item] = value
        doc[section][item].comment("(variant) robustness benchmark")
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.toml"
    header = (f"# Variant {name} of {base.name} for `shakerlab bench --only robustness`:\n"
              f"# {', '.join(f'{k} = {v:g}' for k, v in params.items())}\n")
    path.write_text(header + tomlkit.dumps(doc), encoding="utf-8")
    return RigVariant(name=name, rig=rigfile.load(path), path=path, params=dict(params))


def inner_loop_stable(rig: Rig, *, seconds: float = 1.5) -> bool:
    """True when a 1 mm step of every leg settles (the variant's inner loops are stable)."""
    from shakerlab.simulator.core import Simulator

    sim = Simulator(rig, seed=0)
    n = int(seconds * rig.sample_rate)
    out = sim.step(np.full((n, 6), 1e-3))
    pos = np.asarray(sim.leg_positions)
    late = out[n // 2:, :len(rig.response_names)]
    return bool(np.all(np.isfinite(out)) and np.all(np.abs(pos - 1e-3) < 2e-4)
                and float(np.max(np.std(late, axis=0))) < 0.5)


def rig_variants(n: int, *, out: Path, seed: int = 13, base: Path | None = None,
                 named: bool = True) -> tuple[list[RigVariant], list[str]]:
    """``n`` Latin-hypercube variants of ``base`` (the bundled rig by default), the named ones first.

    Returns the variants and one line per rejected draw (unstable inner loop).
    """
    from shakerlab.rig import bundled_rig_path

    base = base or bundled_rig_path()
    rng = np.random.default_rng(seed)
    keys = list(VARIATION)
    # Latin hypercube: each parameter's range cut in n strata, one draw per stratum
    strata = np.column_stack([rng.permutation(n) for _ in keys])
    u = (strata + rng.random((n, len(keys)))) / max(n, 1)
    variants: list[RigVariant] = []
    rejected: list[str] = []
    drawn: list[tuple[str, dict[str, float], float]] = []
    if named:
        drawn += [(name, p, 0.0) for name, p in NAMED_VARIANTS.items()]
    for i in range(n):
        params = {}
        for j, key in enumerate(keys):
            lo, hi, scale = VARIATION[key]
            params[key] = float(lo * (hi / lo) ** u[i, j]) if scale == "log" else float(lo + (hi - lo) * u[i, j])
        drawn.append((f"variant-{i + 1:02d}", params, float(rng.uniform(0, 2 * np.pi))))
    for name, params, angle in drawn:
        v = make_variant(base, params, out, name, angle=angle)
        if inner_loop_stable(v.rig):
            variants.append(v)
        else:
            rejected.append(f"{name} ({v.describe()}): inner loop not stable, not used")
    return variants, rejected


# --------------------------------------------------------------------------- targets
@dataclass(frozen=True)
class TargetCase:
    """A target of the family: its name, kind and record."""

    name: str
    kind: str
    target: TimeHistory
    description: str


def _shaped(rng: np.random.Generator, n: int, fs: float, fc: float, zeta: float,
            floor: float = 0.05, band: tuple[float, float] = (0.4, 30.0)) -> FloatArray:
    """Unit-RMS Gaussian noise with a second-order resonance at ``fc`` over a flat floor."""
    f = np.fft.rfftfreq(n, 1.0 / fs)
    r = f / fc
    shape = 1.0 / np.sqrt((1 - r**2) ** 2 + (2 * zeta * r) ** 2) + floor
    shape[(f < band[0]) | (f > band[1])] = 0.0
    x = np.fft.irfft(shape * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)), n)
    return x / np.std(x)


def _fade(n: int, fs: float) -> FloatArray:
    """One second's half-cosine fade-in and fade-out (:func:`shakerlab.windows.half_cosine_window`)."""
    return half_cosine_window(n, int(fs))


def _history(data: FloatArray, fs: float, description: str) -> TimeHistory:
    from shakerlab.kinematics import DOF_UNITS
    from shakerlab.signals import Channel, TimeHistory

    units = [u + "/s^2" for u in DOF_UNITS]
    return TimeHistory(data, fs, [Channel(n, u) for n, u in zip(DOF_NAMES, units, strict=True)],
                       metadata={"source": "shakerlab.twr.robustness", "description": description})


def designed_target(kind: str, rig: Rig, *, duration: float, seed: int, level: float = 1.0,
                    ratio: float | None = None) -> TimeHistory:
    """A designed hard target, DOF channels (m/s^2, rad/s^2).

    Kinds: ``"dominant-z"``, ``"dominant-y"``, ``"dominant-x"`` (that DOF at ``level``
    m/s^2 RMS, the five others ``ratio`` (10-20) times smaller, rotations in rad/s^2 as
    at a 1 m arm, half their power coherent with the dominant DOF: a road under a
    machine without suspension); ``"heave"`` (z only, the rest 60x smaller);
    ``"shocks"`` (bumps over a rough road, vertical crest factor above 8); ``"tones"``
    (narrow-band tones at the rig's two softest oil-column modes, in x/pitch and
    y/yaw, over a floor); ``"rotation"`` (roll, pitch and yaw at ``level`` rad/s^2, the
    translations 10x smaller).
    """
    fs = float(rig.sample_rate)
    n = int(round(duration * fs))
    rng = np.random.default_rng(seed)
    data = np.zeros((n, 6))
    if kind.startswith("dominant-") or kind == "heave":
        dom = DOF_NAMES.index("z" if kind == "heave" else kind.split("-")[1])
        r = 60.0 if kind == "heave" else float(ratio if ratio is not None else rng.uniform(10, 20))
        base = _shaped(rng, n, fs, rng.uniform(1.2, 2.5), 0.25)
        for j in range(6):
            if j == dom:
                data[:, j] = level * base
                continue
            own = _shaped(rng, n, fs, rng.uniform(1.0, 4.0), 0.3)
            lagged = np.roll(base, int(rng.integers(0, 40)))
            x = np.sqrt(0.5) * lagged + np.sqrt(0.5) * own
            data[:, j] = level / r * x / np.std(x)
        desc = f"{kind}: {DOF_NAMES[dom]} {level:g} m/s^2 rms, the others {r:.0f}x smaller"
    elif kind == "rotation":
        for j in range(6):
            x = _shaped(rng, n, fs, rng.uniform(1.0, 4.0), 0.3)
            data[:, j] = x * (level if j >= 3 else level / 10.0)
        desc = f"rotation-dominant: roll, pitch, yaw {level:g} rad/s^2 rms, translations 10x smaller"
    elif kind == "shocks":
        for j in range(6):
            data[:, j] = _shaped(rng, n, fs, rng.uniform(1.5, 3.0), 0.3) * (0.25 if j == 2 else 0.06) * level
        t_bumps = np.cumsum(rng.exponential(6.0, size=int(duration / 3) + 5))
        t_bumps = t_bumps[t_bumps < duration - 3.0]
        width = 0.12                                 # s, tyre contact time of a bump
        k = np.arange(int(4 * width * fs))
        pulse = np.exp(-0.5 * ((k / fs - 2 * width) / (0.35 * width)) ** 2)
        pulse = np.gradient(np.gradient(pulse))     # a displacement bump's acceleration
        pulse /= np.max(np.abs(pulse))
        for tb in t_bumps:
            i0 = int(tb * fs)
            amp = level * rng.uniform(2.5, 4.0)
            seg = slice(i0, i0 + k.size)
            data[seg, 2] += amp * pulse[: n - i0]
            data[seg, 4] += 0.3 * amp * rng.choice([-1, 1]) * pulse[: n - i0]
            data[seg, 3] += 0.2 * amp * rng.choice([-1, 1]) * pulse[: n - i0]
        desc = f"shocks: {t_bumps.size} bumps over a rough road, vertical peaks {2.5 * level:g}-{4 * level:g} m/s^2"
    elif kind == "tones":
        from shakerlab.simulator.design import loop_design

        modes = np.sort(loop_design(rig).hydraulic_modes)[:2]
        t = np.arange(n) / fs
        for j in range(6):
            data[:, j] = _shaped(rng, n, fs, 2.0, 0.3) * 0.05 * level
        for mode, pair in zip(modes, ((0, 4), (1, 5)), strict=True):
            f0 = mode * rng.uniform(0.85, 1.1)
            drift = 0.02 * f0 * np.sin(2 * np.pi * t / rng.uniform(15, 30))
            phase = 2 * np.pi * np.cumsum(f0 + drift) / fs
            for j in pair:
                data[:, j] += level * 0.3 * np.sin(phase + rng.uniform(0, 2 * np.pi))
        desc = f"tones at {modes[0]:.1f} and {modes[1]:.1f} Hz (the oil-column modes) x0.85-1.1, in x/pitch and y/yaw"
    else:
        raise ShakerlabError(f"unknown designed target kind {kind!r}")
    data *= _fade(n, fs)[:, None]
    return _history(data, fs, desc)


#: (name, kind, duration s, seed): the family of targets of the full run.
FAMILY: tuple[tuple[str, str, float, int], ...] = (
    ("IX-s2-120s", "synth:IX", 120.0, 2),
    ("XIV-s3-60s", "synth:XIV", 60.0, 3),
    ("XVIII-s1-300s", "synth:XVIII", 300.0, 1),
    ("V-s2-180s", "synth:V", 180.0, 2),
    ("X-s3-90s", "synth:X", 90.0, 3),
    ("dominant-z-90s", "dominant-z", 90.0, 1),
    ("dominant-y-60s", "dominant-y", 60.0, 2),
    ("dominant-x-60s", "dominant-x", 60.0, 3),
    ("heave-60s", "heave", 60.0, 4),
    ("shocks-120s", "shocks", 120.0, 5),
    ("tones-60s", "tones", 60.0, 6),
    ("rotation-60s", "rotation", 60.0, 7),
)


def make_target(kind: str, rig: Rig, *, duration: float, seed: int) -> TimeHistory:
    """A family target: ``"synth:<condition>"`` or a :func:`designed_target` kind."""
    if kind.startswith("synth:"):
        from shakerlab.synth import synthesize

        return synthesize(kind.split(":", 1)[1], duration=duration, seed=seed, sample_rate=rig.sample_rate)
    return designed_target(kind, rig, duration=duration, seed=seed)


# --------------------------------------------------------------------------- a case
def floor_tolerance(floor: FloatArray, tolerance: float = 0.05) -> FloatArray:
    """Per-channel tolerance: ``tolerance``, or 1.5 x the measurement floor where that is larger."""
    return np.maximum(tolerance, 1.5 * np.asarray(floor, dtype=float))


def classic_options(plays: int) -> dict[str, Any]:
    """Classic TWR (thesis eq. 7.1-7.2, as CADA-X did it): sensor space, unweighted per-line SVD
    pseudo-inverse, fixed gain 0.5, no model update, no divergence guard."""
    from shakerlab.twr.indicators import StopCriteria

    return {"space": "sensor", "weighting": None, "gain": 0.5, "model_update": None, "guard_bandwidth": 0.0,
            "stop": StopCriteria(tolerance=1e-9, max_iterations=plays, patience=plays, divergence=1e9,
                                 max_divergences=plays)}


def measure_floor(backend: Any, rep: Any, drive: TimeHistory, repeats: int = 2) -> FloatArray:
    """Per target channel: RMS of the difference of two plays of ``drive`` (fresh noise) over
    the target's RMS, over sqrt 2, band-limited as the indicators are."""
    from shakerlab.twr.indicators import band_limit

    spans = [rep.response_in_target_channels(backend.play(drive)).data for _ in range(repeats)]
    diff = band_limit(spans[0] - spans[1], rep.fs, rep.options.band)
    target = band_limit(rep._target_data, rep.fs, rep.options.band)
    return np.asarray(np.sqrt(np.mean(diff**2, axis=0) / np.mean(target**2, axis=0)) / np.sqrt(2.0))


def _growth(worst: Sequence[float]) -> float:
    """Largest relative growth of the worst DOF over the best of the plays before it."""
    g, best = 0.0, float("inf")
    for w in worst:
        if best < float("inf"):
            g = max(g, w / best - 1.0)
        best = min(best, w)
    return g


def run_case(variant: RigVariant, case: TargetCase, *, plays: int = 6, baseline: bool = True,
             seed: int = 0, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """One rig x target case (see the module docstring). Returns a plain record."""
    from shakerlab.simulator import SimulatorBackend
    from shakerlab.twr.iteration import Replication
    from shakerlab.twr.records import worst_model_error

    rig, target = variant.rig, case.target
    out: dict[str, Any] = {"rig": variant.name, "rig_file": str(variant.path), "rig_params": variant.params,
                           "target": case.name, "target_kind": case.kind, "description": case.description,
                           "duration_s": target.duration}
    t0 = time.perf_counter()
    backend = SimulatorBackend(rig, seed=seed, noise="fresh")
    try:
        with backend:
            opts = dict(options or {})
            # the engine knows the variant's rig file, but a lab's twin starts from what the
            # lab knows: the base rig file's payload, friction, valves and oil
            with_twin = opts.pop("first_drive", "inverse") == "twin"
            rep = Replication(rig, backend, target, **opts)
            reason = rep.reachability()
            if reason is not None:
                out.update(status="unreachable", reason=reason)
                return out
            ident = rep.identify()
            if with_twin:
                from shakerlab.rig import bundled_rig_path, load
                from shakerlab.twr.twin import calibrate

                base = load(bundled_rig_path())     # the family's base (plan)
                rep.use_twin(calibrate(base, ident.drives, ident.responses, records=rep.options.twin_records))
            inds, gains, missed = [], [], []
            for res in rep.iterate():
                inds.append(res.indicators)
                gains.append(res.gain_scale)
                if res.model_error is not None:
                    missed.append(res.model_error)
                if res.iteration >= plays:
                    break
            per_dof = [ind.rms_ratio.tolist() for ind in inds]
            worst = [ind.worst_rms_ratio for ind in inds]
            names = [ind.names[int(np.argmax(ind.rms_ratio))] for ind in inds]
            if (twin_record := rep.twin_record()) is not None:
                out["twin"] = {**twin_record, "correction_worst": [list(w) for w in rep.twin_correction_worst],
                               "predicted": [None if math.isnan(p) else p for p in rep.twin_predicted],
                               "trust": list(rep.twin_trust)}
            floor = measure_floor(backend, rep, rep.best_drive)
            tol = floor_tolerance(floor, 0.05)
            ratio = [float(np.max(np.asarray(r) / tol)) for r in per_dof]
            reached = next((k + 1 for k, r in enumerate(ratio) if r <= 1.0), None)
            best_k = int(np.argmin(ratio))
            # the worst DOF against its tolerance in the best play, and where its error lies
            worst_dof = rep._target_names[int(np.argmax(np.asarray(per_dof[best_k]) / tol))]
            located = inds[best_k].error_location(worst_dof)
            first = inds[0]
            first_off = first.off_target_error()
            out.update(
                status="ok", names=list(rep._target_names), floor=floor.tolist(), tolerance=tol.tolist(),
                engine_floor=None if rep.floor is None else rep.floor.tolist(),
                per_play=per_dof, worst=worst, worst_name=names, gain_scale=gains,
                plays=len(worst), plays_to_tolerance=reached, first_worst=worst[0],
                final_worst=float(np.max(per_dof[best_k])), final_ratio_to_tolerance=ratio[best_k],
                largest_growth=_growth(worst), identification_s=ident.played_duration,
                final_error_location=None if located is None else dict(
                    zip(("name", "band", "error_share", "target_share"), located, strict=True)),
                first_off_target=float(first_off[int(np.argmax(first.rms_ratio))]),
                model_error=missed,
                model_error_median=float(np.median([w[1] for m in missed if (w := worst_model_error(m))]))
                if missed else None,
            )
            if baseline:
                classic = Replication(rig, backend, target, **classic_options(plays))
                classic.use_model(ident)
                cw = [float(r.indicators.rms_ratio.max()) for r in classic.iterate()]
                out.update(classic_worst=cw, classic_final=cw[-1],
                           classic_over_ours=cw[-1] / max(out["final_worst"], 1e-12))
    except ShakerlabError as exc:
        out.update(status="error", reason=str(exc))
    out["wall_s"] = time.perf_counter() - t0
    return out


def target_family(rig: Rig, *, quick: bool = False) -> list[TargetCase]:
    """The family's targets (:data:`FAMILY`); ``quick``: three short ones."""
    fam = FAMILY if not quick else (("dominant-z-40s", "dominant-z", 40.0, 1), ("XVIII-s2-40s", "synth:XVIII", 40.0, 2),
                                    ("shocks-40s", "shocks", 40.0, 5))
    cases = []
    for name, kind, duration, seed in fam:
        th = make_target(kind, rig, duration=duration, seed=seed)
        cases.append(TargetCase(name=name, kind=kind, target=th,
                                description=th.metadata.get("description", kind)))
    return cases


@dataclass
class _Plan:
    variants: list[RigVariant]
    targets: list[TargetCase]
    pairs: list[tuple[int, int]]
    rejected: list[str] = field(default_factory=list)


def plan(*, quick: bool, out: Path, seed: int = 13) -> _Plan:
    """The cases of a run: every named variant with three targets, each Latin-hypercube
    variant with its share of the others (full: 28 cases over 10 rigs and 12 targets)."""
    n_lhs = 1 if quick else 8
    variants, rejected = rig_variants(n_lhs, out=out, seed=seed, named=True)
    targets = target_family(variants[0].rig, quick=quick)
    pairs: list[tuple[int, int]] = []
    if quick:
        pairs = [(0, 0), (1, 1), (2, 2)][: len(variants)]
        return _Plan(variants, targets, pairs, rejected)
    names = [t.name for t in targets]
    for vi, v in enumerate(variants):
        if v.name == "heavy-slow":
            chosen = ["IX-s2-120s", "dominant-z-90s", "shocks-120s"]
        elif v.name == "light-soft":
            chosen = ["XIV-s3-60s", "dominant-y-60s", "tones-60s"]
        else:
            k = vi - len(NAMED_VARIANTS)
            chosen = [names[(k * 3 + j) % len(names)] for j in range(3)][: 3 if k % 4 else 2]
        pairs += [(vi, names.index(c)) for c in chosen]
    return _Plan(variants, targets, pairs, rejected)


def bench_robustness(quick: bool = False, *, out: Path | None = None, seed: int = 13, jobs: int = 1,
                     first_drive: str = "inverse", twin_corrections: int = 0, twin_plays: int | None = None,
                     twin_search: int | None = None, twin_trust: float | None = None,
                     **kw: Any) -> dict[str, Any]:
    """``shakerlab bench --only robustness [--seed N] [--jobs N] [--first-drive twin]``: the
    distribution over the family (module docstring); ``seed`` draws the Latin-hypercube rig
    variants (:func:`plan`), ``jobs`` runs that many cases at once in worker processes (every
    case is seeded on its own, so the numbers do not depend on it); ``first_drive="twin"``
    makes every case's first drive on a twin calibrated from the base rig file
    (:func:`run_case`), ``twin_corrections`` > 0 every correction too (and implies it), with
    ``twin_search`` band-search plays each and the twin's starting trust ``twin_trust``;
    ``twin_plays`` the first drive's offline iterations (None: the options' defaults)."""
    from concurrent.futures import ProcessPoolExecutor

    if jobs < 1:
        raise ShakerlabError(f"robustness jobs must be >= 1, got {jobs}")
    with tempfile.TemporaryDirectory(prefix="shakerlab-robustness-") as tmp:
        folder = out or Path(tmp)
        p = plan(quick=quick, out=folder, seed=seed)
        args = [(p.variants[vi], p.targets[ti]) for vi, ti in p.pairs]
        if twin_corrections:
            first_drive = "twin"
            kw["options"] = {**kw.get("options", {}), "twin_corrections": twin_corrections}
            if twin_search is not None:
                kw["options"]["twin_search"] = twin_search
            if twin_trust is not None:
                kw["options"]["twin_trust"] = twin_trust
        if first_drive != "inverse":
            kw["options"] = {**kw.get("options", {}), "first_drive": first_drive}
            if twin_plays is not None:
                kw["options"]["twin_plays"] = twin_plays
        if jobs == 1:
            results = (run_case(v, t, **kw) for v, t in args)
            cases = _reported(results, len(args))
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = [pool.submit(run_case, v, t, **kw) for v, t in args]
                cases = _reported((f.result() for f in futures), len(args))
    return summarise(cases, p.rejected)


def _reported(results: Any, n: int) -> list[dict[str, Any]]:
    """The cases in plan order, a line for each as it ends (the full family takes a while)."""
    cases = []
    for k, c in enumerate(results, 1):
        cases.append(c)
        print(f"robustness case {k}/{n}: {_case_line(c)}", file=sys.stderr, flush=True)
    return cases


def _case_line(c: dict[str, Any]) -> str:
    head = f"{c['rig']} x {c['target']}"
    if c.get("status") != "ok":
        return f"{head}: {c.get('status')} ({c.get('reason', '')})"
    return f"{head}: {_outcome(c)}, {c['wall_s']:.0f} s"


def _outcome(c: dict[str, Any]) -> str:
    """A finished case in one phrase: plays to tolerance, final, first play, growth, baseline."""
    reached = c["plays_to_tolerance"]
    return (f"plays {reached if reached is not None else '>' + str(c['plays'])}, "
            f"final {c['final_worst']:.3f} ({c['final_ratio_to_tolerance']:.2f} x tol), "
            f"first {c['first_worst']:.2f}, growth {100 * c['largest_growth']:.0f} %, "
            f"classic/ours {c.get('classic_over_ours', float('nan')):.1f}, "
            f"model error {_fmt(c.get('model_error_median'))}{_location(c)}")


def _location(c: dict[str, Any]) -> str:
    loc = c.get("final_error_location")
    if loc is None:
        return ""
    return (f"; {loc['name']}'s error {100 * loc['error_share']:.0f} % in {loc['band']} "
            f"(target {100 * loc['target_share']:.1f} %)")


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def summarise(cases: list[dict[str, Any]], rejected: Sequence[str] = ()) -> dict[str, Any]:
    """Rows for ``shakerlab bench``: one per case, then the distribution."""
    rows: dict[str, Any] = {}
    ok = [c for c in cases if c.get("status") == "ok"]
    for c in cases:
        key = f"{c['rig']} x {c['target']}"
        if c.get("status") != "ok":
            rows[key] = {"value": c.get("status"), "goal": c.get("reason", "")[:160], "ok": False}
            continue
        floors = " ".join(f"{n} {f:.3f}" for n, f in zip(c["names"], c["floor"], strict=True))
        reached = c["plays_to_tolerance"]
        rows[key] = {
            "value": _outcome(c),
            "goal": f"floor {floors}",
            "ok": bool(reached is not None and reached <= 6 and c["first_worst"] < 1.0
                       and c["largest_growth"] <= 0.10),
        }
    if ok:
        plays = np.array([c["plays_to_tolerance"] if c["plays_to_tolerance"] is not None else np.inf for c in ok])
        final = np.array([c["final_ratio_to_tolerance"] for c in ok])
        first = np.array([c["first_worst"] for c in ok])
        growth = np.array([c["largest_growth"] for c in ok])

        def dist(a: FloatArray, fmt: str = "{:.2f}") -> str:
            # plays to tolerance are inf where a case never reached it: interpolating between
            # two of them would give nan, so the percentile is then an observed value
            p90 = np.percentile(a, 90) if np.all(np.isfinite(a)) else np.percentile(a, 90, method="higher")
            return (f"median {fmt.format(np.median(a))}, p90 {fmt.format(p90)}, "
                    f"worst {fmt.format(np.max(a))}")

        rows["cases reaching the tolerance within 6 plays"] = {
            "value": f"{int(np.sum(plays <= 6))} of {len(ok)}", "goal": "all", "ok": bool(np.all(plays <= 6))}
        rows["plays to tolerance"] = {"value": dist(plays, "{:.1f}"), "goal": "median <= 4",
                                      "ok": bool(np.median(plays) <= 4)}
        rows["final worst DOF / tolerance"] = {"value": dist(final), "goal": "<= 1", "ok": bool(np.max(final) <= 1)}
        rows["first play worst DOF"] = {"value": dist(first), "goal": "< 1", "ok": bool(np.max(first) < 1)}
        rows["largest growth of the worst DOF"] = {"value": dist(100 * growth, "{:.0f} %"), "goal": "<= 10 %",
                                                   "ok": bool(np.max(growth) <= 0.10)}
        me = np.array([c["model_error_median"] for c in ok if c.get("model_error_median") is not None])
        if me.size:
            rows["model error of a correction (median over the plays, worst channel)"] = {
                "value": dist(me), "goal": "0: the model predicts what its corrections do; 1: it predicts "
                                           "nothing of it"}
        locs = [c["final_error_location"] for c in ok if c.get("final_error_location")]
        if locs:
            own = [loc for loc in locs if loc["target_share"] < OFF_TARGET_SHARE]
            rows["where the final worst DOF's error lies"] = {
                "value": f"in {len(own)} of {len(locs)} cases mostly in a band holding < "
                         f"{100 * OFF_TARGET_SHARE:.0f} % of the target (the rig's own motion); the "
                         f"largest band's share of the error {dist(np.array([loc['error_share'] for loc in locs]))}",
                "goal": "a diagnosis, not a goal"}
        off = np.array([c["first_off_target"] for c in ok if "first_off_target" in c])
        if off.size:
            rows["first play's worst DOF, error off the target's bands alone"] = {
                "value": f"{dist(off)}; above 1 (worse than no drive from the error there alone) "
                         f"in {int(np.sum(off > 1))} of {off.size}",
                "goal": "a diagnosis: the error the first drive leaves where the target has almost nothing"}
        twins = [c["twin"] for c in ok if c.get("twin")]
        if twins:
            used = [t for t in twins if t["usable"]]
            rows["twin: fit residual (mean square, sensors / RMS)"] = {
                "value": f"{dist(np.array([t['residual'] for t in twins]), '{:.2g}')}; used in {len(used)} of "
                         f"{len(twins)} (at most {MAX_TWIN_RESIDUAL:g}), fit "
                         f"{dist(np.array([t['compute_time_s'] for t in twins]), '{:.0f} s')}",
                "goal": "a diagnosis: how well the rig file's simulator, calibrated, explains the rig"}
        cl = np.array([c["classic_over_ours"] for c in ok if "classic_over_ours" in c])
        if cl.size:
            rows["classic TWR / ours after 6 plays"] = {"value": dist(cl, "{:.1f}"), "goal": "median >= 2",
                                                        "ok": bool(np.median(cl) >= 2)}
    for line in rejected:
        rows[f"rejected: {line.split(' ')[0]}"] = {"value": "not used", "goal": line}
    rows["_details"] = {"cases": cases, "rejected": list(rejected)}
    return rows
