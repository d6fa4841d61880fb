"""Rig definitions: the description of a hexapod shaker in a TOML file.

``load(path) -> Rig`` parses and validates a rig file. Every error is a
:class:`~shakerlab.errors.RigFileError` whose message names the file, the key
(``section.key``) and the problem: unknown keys, missing keys, wrong types, wrong units,
non-physical values, and a geometry that is not a valid Stewart platform at home
(coincident joints, legs of unequal mid-stroke length, a singular Jacobian).

Numbers in a rig file are in SI units unless written as a quantity string with a unit
of the key's dimension (``rated_flow = "90 l/min"``, ``supply_pressure = "16 MPa"``).
The schema below (:data:`SCHEMA`) lists each section's keys, their dimension, whether
they are required and their physical range; ``rigs/leuven-hexapod.toml`` is the
annotated reference file.

Channels: ``[[drive]]`` tables define the six drive channels, one per cylinder, whose
values in drive files are position setpoints in m of piston extension from mid-stroke;
``scale`` converts them to the controller's units (V or counts) for hardware.
``[[sensor]]`` tables define the response channels: accelerometers with position (m,
platform frame) and sensing direction on the platform.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shakerlab.errors import RigFileError

if TYPE_CHECKING:
    from shakerlab.kinematics import Geometry
from shakerlab.units import UnitError, parse_quantity

FloatArray = NDArray[np.float64]

DEFAULT_RIG = "leuven-hexapod"


# --------------------------------------------------------------------------- schema
@dataclass(frozen=True)
class Key:
    """One key of a rig-file section.

    ``dim`` is a dimension of :mod:`shakerlab.units`, or ``"str"``, ``"int"``, ``"bool"``,
    ``"vec3"`` (three lengths), ``"vec3u"`` (three dimensionless numbers), ``"mat3"``
    (3x3 inertia), ``"joints"`` (6x3 lengths), ``"list"`` (list of ints/floats).
    ``lo``/``hi`` bound the SI value (exclusive lower bound when ``lo_open``).
    """

    dim: str
    required: bool = True
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = True
    default: Any = None


SCHEMA: dict[str, dict[str, Key]] = {
    "rig": {
        "name": Key("str"),
        "description": Key("str", required=False, default=""),
        "sample_rate": Key("frequency", lo=0.0, hi=1e5),
    },
    "platform": {
        "size": Key("list"),
        "mass": Key("mass", lo=0.0, hi=1e5),
        "inertia": Key("mat3"),
        "cog": Key("vec3"),
        "first_mode_frequency": Key("frequency", lo=1.0, hi=1e4),
        "first_mode_damping": Key("dimensionless", lo=0.0, hi=1.0),
        "first_mode_shape": Key("vec3u", required=False, default=[0.0, 0.0, 1.0]),
        "first_mode_mass": Key("mass", required=False, lo=0.0, hi=1e6, default=60.0),
    },
    "payload": {
        "kind": Key("str"),
        "mass": Key("mass", lo=0.0, lo_open=False, hi=1e5),
        "cog": Key("vec3"),
        "inertia": Key("mat3"),
    },
    "geometry": {
        "home_height": Key("length", lo=0.0, hi=20.0),
        "base_joints": Key("joints"),
        "platform_joints": Key("joints"),
        "joint_friction": Key("dimensionless", lo=0.0, lo_open=False, hi=1e6),
    },
    "cylinder": {
        "stroke": Key("length", lo=0.0, hi=5.0),
        "piston_diameter": Key("length", lo=0.0, hi=1.0),
        "rod_diameter": Key("length", lo=0.0, hi=1.0),
        "dead_volume": Key("volume", lo=0.0, hi=1.0),
        "line_volume": Key("volume", lo=0.0, lo_open=False, hi=1.0),
        "moving_mass": Key("mass", lo=0.0, hi=1e4),
        "end_stop_stiffness": Key("stiffness", lo=0.0, hi=1e12),
        "end_stop_damping": Key("damping", lo=0.0, lo_open=False, hi=1e9),
        "coulomb_friction": Key("force", lo=0.0, lo_open=False, hi=1e6),
        "static_friction": Key("force", lo=0.0, lo_open=False, hi=1e6),
        "stribeck_velocity": Key("velocity", lo=0.0, hi=10.0),
        "viscous_friction": Key("damping", lo=0.0, lo_open=False, hi=1e9),
    },
    "valve": {
        "kind": Key("str", required=False, default="two-stage four-way"),
        "bandwidth": Key("frequency", lo=0.0, hi=1e4),
        "damping": Key("dimensionless", lo=0.0, hi=10.0),
        "rated_flow": Key("flow", lo=0.0, hi=1.0),
        "rated_pressure_drop": Key("pressure", lo=0.0, hi=1e9),
        "leakage_coefficient": Key("dimensionless", lo=0.0, lo_open=False, hi=1e-6),
    },
    "hydraulics": {
        "supply_pressure": Key("pressure", lo=0.0, hi=1e9),
        "tank_pressure": Key("pressure", lo=0.0, lo_open=False, hi=1e8),
        "pump_flow": Key("flow", lo=0.0, hi=10.0),
        "pump_power": Key("power", lo=0.0, hi=1e8),
        "bulk_modulus": Key("pressure", lo=1e7, hi=1e11),
        "accumulator_volume": Key("volume", lo=0.0, lo_open=False, hi=10.0),
        "pump_response_time": Key("time", required=False, lo=0.0, hi=10.0, default=0.01),
    },
    "controller": {
        "rate": Key("frequency", lo=0.0, hi=1e6),
        "position_gain": Key("per_length", lo=0.0, hi=1e6),
        "velocity_gain": Key("time", lo=0.0, lo_open=False, hi=10.0),
        "pressure_gain": Key("dimensionless", lo=0.0, lo_open=False, hi=1.0),
        "delay_samples": Key("int", lo=0, lo_open=False, hi=100),
        "setpoint_bits": Key("int", lo=1, lo_open=False, hi=32),
        "feedback_bits": Key("int", lo=1, lo_open=False, hi=32),
        "pressure_feedback_corner": Key("frequency", required=False, lo=0.0, lo_open=False, hi=1e4, default=0.0),
    },
    "envelope": {
        "max_acceleration": Key("acceleration", lo=0.0, hi=1e4),
        "stroke_margin": Key("length", lo=0.0, lo_open=False, hi=1.0),
        "dof_amplitude": Key("list"),
    },
    "spec": {
        "payload_mass": Key("mass", lo=0.0, hi=1e5),
        "points": Key("list"),
    },
    "sensors": {
        "model": Key("str"),
        "range": Key("acceleration", lo=0.0, hi=1e5),
        "adc_bits": Key("int", lo=1, lo_open=False, hi=32),
        "noise_density": Key("dimensionless", lo=0.0, hi=1.0),
        "anti_alias_frequency": Key("frequency", lo=0.0, hi=1e5),
        "L1": Key("length", lo=0.0, hi=10.0),
        "L2": Key("length", lo=0.0, hi=10.0),
    },
    "hardware": {
        "can_interface": Key("str", required=False, default="virtual"),
        "can_channel": Key("str", required=False, default="shakerlab"),
        "can_bitrate": Key("int", required=False, lo=10_000, hi=8_000_000, default=1_000_000),
        "valve_node_ids": Key("list", required=False, default=[1, 2, 3, 4, 5, 6]),
        "valve_profile": Key("str", required=False, default="cia408"),
        "valve_eds": Key("any", required=False, default=""),
        "daq_port": Key("str", required=False, default=""),
        "daq_baudrate": Key("int", required=False, lo=1200, hi=100_000_000, default=3_000_000),
    },
}

DRIVE_KEYS: dict[str, Key] = {
    "name": Key("str"),
    "leg": Key("int", lo=1, lo_open=False, hi=6),
    "unit": Key("str"),
    "scale": Key("dimensionless", lo=0.0, hi=1e12),
    "controller_unit": Key("str"),
}
SENSOR_KEYS: dict[str, Key] = {
    "name": Key("str"),
    "position": Key("vec3"),
    "direction": Key("vec3u"),
    "unit": Key("str"),
    "description": Key("str", required=False, default=""),
}
SECTION_ARRAYS = {"drive": DRIVE_KEYS, "sensor": SENSOR_KEYS}


# --------------------------------------------------------------------------- model
@dataclass(frozen=True)
class Platform:
    size: tuple[float, float]          #: m, x by y
    mass: float                        #: kg
    inertia: FloatArray                #: (3, 3) kg m^2 about the cog
    cog: FloatArray                    #: (3,) m, platform frame
    first_mode_frequency: float        #: Hz, loaded with the nominal payload
    first_mode_damping: float          #: fraction of critical
    first_mode_shape: FloatArray       #: (3,) direction of the flexible mode's motion at the sensors
    first_mode_mass: float = 60.0      #: kg, participating mass of the flexible mode (joints fixed)


@dataclass(frozen=True)
class Payload:
    kind: str                          #: "rigid" (a suspended cab is chosen at play time)
    mass: float                        #: kg
    cog: FloatArray                    #: (3,) m, platform frame
    inertia: FloatArray                #: (3, 3) kg m^2 about the cog


@dataclass(frozen=True)
class Cylinder:
    stroke: float                      #: m
    piston_diameter: float             #: m
    rod_diameter: float                #: m
    dead_volume: float                 #: m^3, each chamber at its end of stroke
    line_volume: float                 #: m^3, valve-to-chamber line, each side
    moving_mass: float                 #: kg, piston and rod
    end_stop_stiffness: float          #: N/m
    end_stop_damping: float            #: N s/m
    coulomb_friction: float            #: N, F_C of thesis eq. 4.5
    static_friction: float             #: N, F_s of eq. 4.5
    stribeck_velocity: float           #: m/s, xdot_s of eq. 4.5
    viscous_friction: float            #: N s/m, F_v of eq. 4.5

    @property
    def piston_area(self) -> float:
        """Piston-side (cap) area, m^2."""
        return math.pi * self.piston_diameter**2 / 4.0

    @property
    def annulus_area(self) -> float:
        """Rod-side (annulus) area, m^2."""
        return math.pi * (self.piston_diameter**2 - self.rod_diameter**2) / 4.0


@dataclass(frozen=True)
class Valve:
    kind: str
    bandwidth: float                   #: Hz, -3 dB / 90 deg of the spool
    damping: float                     #: spool damping ratio
    rated_flow: float                  #: m^3/s at the rated pressure drop, full opening
    rated_pressure_drop: float         #: Pa, total over both lands
    leakage_coefficient: float         #: m^3/(s Pa), cross-port leakage


@dataclass(frozen=True)
class Hydraulics:
    supply_pressure: float             #: Pa
    tank_pressure: float               #: Pa
    pump_flow: float                   #: m^3/s
    pump_power: float                  #: W
    bulk_modulus: float                #: Pa, effective (oil with entrained air and hoses)
    accumulator_volume: float          #: m^3, gas volume at supply pressure
    pump_response_time: float = 0.01   #: s, time constant of the pump's pressure compensator


@dataclass(frozen=True)
class Controller:
    rate: float                        #: Hz, inner-loop controller rate
    position_gain: float               #: 1/m: spool opening (fraction of full) per m of position error
    velocity_gain: float               #: s: velocity feedback, u = Kp (e - Kv v)
    pressure_gain: float               #: load-pressure feedback: u -= Kpl p_load / p_supply
    delay_samples: int                 #: controller samples of transport delay
    setpoint_bits: int
    feedback_bits: int
    pressure_feedback_corner: float = 0.0  #: Hz, high-pass corner of the pressure feedback (0: static)


@dataclass(frozen=True)
class Envelope:
    half_stroke: float                 #: m, usable extension from mid-stroke (stroke/2 - margin)
    max_velocity: FloatArray           #: (6,) m/s, leg velocity from rated valve flow over piston area
    max_acceleration: float            #: m/s^2, leg acceleration
    dof_amplitude: FloatArray          #: (6,) m / rad, the rig's rated single-DOF amplitudes


@dataclass(frozen=True)
class SpecPoint:
    frequency: float                   #: Hz
    amplitude: float                   #: m, single-DOF translational amplitude


@dataclass(frozen=True)
class DriveChannel:
    name: str
    leg: int                           #: 1-based cylinder index
    unit: str                          #: "m" (extension from mid-stroke)
    scale: float                       #: controller units per m
    controller_unit: str               #: "V" or "counts"


@dataclass(frozen=True)
class SensorChannel:
    name: str
    position: FloatArray               #: (3,) m in the platform frame
    direction: FloatArray              #: (3,) unit sensing direction in the platform frame
    unit: str
    description: str


@dataclass(frozen=True)
class Sensors:
    model: str
    range: float                       #: m/s^2 full scale (+-)
    adc_bits: int
    noise_density: float               #: g/sqrt(Hz)
    anti_alias_frequency: float        #: Hz
    L1: float                          #: m, L-shape arm along x (thesis eq. 3.1)
    L2: float                          #: m, L-shape arm along y


#: rig-file names of the valve interfaces (``hardware.valve_profile``; meaning in
#: :mod:`shakerlab.drivers.cia408`)
VALVE_PROFILES = ("cia408", "shakerlab16")


@dataclass(frozen=True)
class Hardware:
    """The ``[hardware]`` section: the CAN bus (python-can ``interface``, ``channel``,
    ``bitrate``), the valve nodes and the DAQ's serial port.

    ``valve_eds`` holds one EDS path per valve node (in ``valve_node_ids`` order), made
    absolute against the rig file's folder; empty when the rig file names none.
    """

    can_interface: str
    can_channel: str
    can_bitrate: int
    valve_node_ids: tuple[int, ...]
    daq_port: str
    daq_baudrate: int
    valve_profile: str = "cia408"
    valve_eds: tuple[Path, ...] = ()


@dataclass(frozen=True)
class Rig:
    """A validated rig definition. Arrays are read-only. Units are SI."""

    name: str
    description: str
    source: Path
    sample_rate: float                 #: Hz, drive and response I/O rate
    platform: Platform
    payload: Payload
    home_height: float                 #: m
    base_joints: FloatArray            #: (6, 3) m, base frame
    platform_joints: FloatArray        #: (6, 3) m, platform frame, at home
    joint_friction: float              #: N m s/rad, viscous, per joint
    cylinder: Cylinder
    valve: Valve
    hydraulics: Hydraulics
    controller: Controller
    envelope: Envelope
    spec_payload_mass: float
    spec: tuple[SpecPoint, ...]
    sensors: Sensors
    drive_channels: tuple[DriveChannel, ...]
    response_channels: tuple[SensorChannel, ...]
    hardware: Hardware
    raw: Mapping[str, Any] = field(repr=False)
    #: the rig file's text as read (what run files store)
    text: str = field(default="", repr=False)

    @cached_property
    def geometry(self) -> Geometry:
        from shakerlab.kinematics import Geometry

        return Geometry(self.base_joints, self.platform_joints, self.home_height)

    @property
    def drive_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.drive_channels)

    @property
    def response_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.response_channels)

    @property
    def mid_stroke_length(self) -> float:
        """Leg length at mid-stroke (home), m."""
        from shakerlab.kinematics import home_lengths

        return float(np.mean(home_lengths(self)))

    def count_step(self, bits: int) -> float:
        """m: one count of a ``bits``-wide leg position interface spanning the cylinder stroke."""
        return float(self.cylinder.stroke) / 2.0**bits

    @property
    def setpoint_step(self) -> float:
        """m: one count of the controllers' leg setpoint, ``controller.setpoint_bits`` over the
        cylinder stroke (4.58 um for the bundled rig's 16 bits over 0.3 m). The simulated
        controllers round to it and the 16-bit CiA 408 valve profile's position objects count in it."""
        return self.count_step(self.controller.setpoint_bits)

    @property
    def feedback_step(self) -> float:
        """m: one count of the controllers' leg position feedback, ``controller.feedback_bits``
        over the cylinder stroke."""
        return self.count_step(self.controller.feedback_bits)

    def to_toml_text(self) -> str:
        """The rig file's text as it was read (stored in run files)."""
        return self.text


# --------------------------------------------------------------------------- loading
def bundled_rig_path(name: str = DEFAULT_RIG) -> Path:
    """Path of a rig file shipped with the package (``shakerlab.rigs``)."""
    ref = resources.files("shakerlab.rigs").joinpath(f"{name}.toml")
    return Path(str(ref))


def resolve(path_or_name: str | Path | None) -> Path:
    """A rig argument as given on the command line: a file path or a bundled rig's name."""
    if path_or_name is None:
        return bundled_rig_path()
    p = Path(path_or_name)
    if p.suffix == "" and not p.exists():
        candidate = bundled_rig_path(str(path_or_name))
        if candidate.exists():
            return candidate
    return p


def load(path: str | Path | None = None) -> Rig:
    """Load and validate a rig file (default: the bundled Leuven hexapod).

    Raises:
        RigFileError: naming the file, the key and the problem.
    """
    src = resolve(path)
    try:
        text = src.read_bytes()
    except FileNotFoundError:
        raise RigFileError(f"{src}: rig file not found") from None
    except OSError as exc:
        raise RigFileError(f"{src}: cannot read rig file: {exc.strerror}") from None
    try:
        decoded = text.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RigFileError(f"{src}: not valid TOML: {exc}") from None
    return loads(decoded, source=src)


def loads(text: str, *, source: str | Path = "<string>") -> Rig:
    """Validate a rig file's text; ``source`` names it in errors and becomes :attr:`Rig.source`.

    Run files keep their rig file's text and are read back through this.

    Raises:
        RigFileError: naming ``source``, the key and the problem.
    """
    src = Path(source)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RigFileError(f"{src}: not valid TOML: {exc}") from None
    return _Builder(src, doc, text).build()


class _Builder:
    def __init__(self, src: Path, doc: dict[str, Any], text: str = "") -> None:
        self.src = src
        self.doc = doc
        self.text = text

    def fail(self, key: str, problem: str) -> RigFileError:
        return RigFileError(f"{self.src}: {key}: {problem}")

    # -- value conversion ---------------------------------------------------
    def value(self, where: str, spec: Key, raw: Any) -> Any:
        d = spec.dim
        if d == "str":
            if not isinstance(raw, str):
                raise self.fail(where, f"expected a string, got {type(raw).__name__}")
            return raw
        if d == "bool":
            if not isinstance(raw, bool):
                raise self.fail(where, f"expected true or false, got {type(raw).__name__}")
            return raw
        if d == "int":
            if isinstance(raw, bool) or not isinstance(raw, int):
                raise self.fail(where, f"expected an integer, got {type(raw).__name__}")
            self.bounds(where, spec, float(raw))
            return raw
        if d == "any":
            return raw
        if d == "list":
            if not isinstance(raw, list):
                raise self.fail(where, f"expected an array, got {type(raw).__name__}")
            return raw
        if d in ("vec3", "vec3u"):
            return self.vector(where, raw, 3, "length" if d == "vec3" else "dimensionless")
        if d == "mat3":
            m = self.matrix(where, raw, (3, 3), "inertia")
            if not np.allclose(m, m.T, atol=1e-9 * max(1.0, float(np.abs(m).max()))):
                raise self.fail(where, "inertia tensor must be symmetric")
            if np.any(np.linalg.eigvalsh(m) <= 0):
                raise self.fail(where, "inertia tensor must be positive definite")
            return m
        if d == "joints":
            return self.matrix(where, raw, (6, 3), "length")
        try:
            v = parse_quantity(raw, d)
        except UnitError as exc:
            raise self.fail(where, str(exc)) from None
        if not math.isfinite(v):
            raise self.fail(where, "value must be finite")
        self.bounds(where, spec, v)
        return v

    def bounds(self, where: str, spec: Key, v: float) -> None:
        if spec.lo is not None and (v <= spec.lo if spec.lo_open else v < spec.lo):
            op = ">" if spec.lo_open else ">="
            raise self.fail(where, f"non-physical value {v:g}: must be {op} {spec.lo:g}")
        if spec.hi is not None and v > spec.hi:
            raise self.fail(where, f"non-physical value {v:g}: must be <= {spec.hi:g}")

    def vector(self, where: str, raw: Any, n: int, dim: str) -> FloatArray:
        if not isinstance(raw, list) or len(raw) != n:
            raise self.fail(where, f"expected an array of {n} numbers")
        out = np.empty(n)
        for i, item in enumerate(raw):
            try:
                out[i] = parse_quantity(item, dim)
            except UnitError as exc:
                raise self.fail(f"{where}[{i}]", str(exc)) from None
        if not np.all(np.isfinite(out)):
            raise self.fail(where, "values must be finite")
        out.setflags(write=False)
        return out

    def matrix(self, where: str, raw: Any, shape: tuple[int, int], dim: str) -> FloatArray:
        if not isinstance(raw, list) or len(raw) != shape[0]:
            raise self.fail(where, f"expected {shape[0]} rows of {shape[1]} numbers")
        rows = [self.vector(f"{where}[{i}]", r, shape[1], dim) for i, r in enumerate(raw)]
        m = np.array(rows)
        m.setflags(write=False)
        return m

    def section(self, name: str) -> dict[str, Any]:
        schema = SCHEMA[name]
        raw = self.doc.get(name)
        if raw is None:
            if all(not k.required for k in schema.values()):
                raw = {}
            else:
                raise self.fail(f"[{name}]", "missing section")
        if not isinstance(raw, dict):
            raise self.fail(f"[{name}]", "must be a table")
        return self.table(name, raw, schema)

    def table(self, where: str, raw: dict[str, Any], schema: dict[str, Key]) -> dict[str, Any]:
        for key in raw:
            if key not in schema:
                known = ", ".join(schema)
                raise self.fail(f"{where}.{key}", f"unknown key (known: {known})")
        out: dict[str, Any] = {}
        for key, spec in schema.items():
            if key not in raw:
                if spec.required:
                    raise self.fail(f"{where}.{key}", "missing key")
                out[key] = spec.default
                continue
            out[key] = self.value(f"{where}.{key}", spec, raw[key])
        return out

    # -- assembly -------------------------------------------------------------
    def build(self) -> Rig:
        for key in self.doc:
            if key not in SCHEMA and key not in SECTION_ARRAYS:
                known = ", ".join([*SCHEMA, *SECTION_ARRAYS])
                raise self.fail(f"[{key}]", f"unknown section (known: {known})")
        s = {name: self.section(name) for name in SCHEMA}
        plat = s["platform"]
        size = self.vector("platform.size", plat["size"], 2, "length")
        if np.any(size <= 0):
            raise self.fail("platform.size", "platform dimensions must be > 0")
        shape = np.asarray(plat["first_mode_shape"], dtype=float)
        if np.linalg.norm(shape) == 0:
            raise self.fail("platform.first_mode_shape", "must not be the zero vector")
        platform = Platform(
            size=(float(size[0]), float(size[1])), mass=plat["mass"], inertia=plat["inertia"],
            cog=plat["cog"], first_mode_frequency=plat["first_mode_frequency"],
            first_mode_damping=plat["first_mode_damping"], first_mode_shape=shape / np.linalg.norm(shape),
            first_mode_mass=plat["first_mode_mass"],
        )
        pay = s["payload"]
        if pay["kind"] != "rigid":
            raise self.fail("payload.kind", f"unknown payload kind {pay['kind']!r} (known: 'rigid')")
        payload = Payload(kind=pay["kind"], mass=pay["mass"], cog=pay["cog"], inertia=pay["inertia"])
        cyl = Cylinder(**s["cylinder"])
        if cyl.rod_diameter >= cyl.piston_diameter:
            raise self.fail("cylinder.rod_diameter", "rod diameter must be smaller than the piston diameter")
        if cyl.static_friction < cyl.coulomb_friction:
            raise self.fail("cylinder.static_friction", "static friction must be >= Coulomb friction (eq. 4.5)")
        valve = Valve(**s["valve"])
        hyd = Hydraulics(**s["hydraulics"])
        if hyd.tank_pressure >= hyd.supply_pressure:
            raise self.fail("hydraulics.tank_pressure", "tank pressure must be below the supply pressure")
        if valve.rated_pressure_drop > hyd.supply_pressure - hyd.tank_pressure:
            raise self.fail("valve.rated_pressure_drop", "rated pressure drop exceeds supply minus tank pressure")
        ctl = Controller(**s["controller"])
        if ctl.rate < s["rig"]["sample_rate"]:
            raise self.fail("controller.rate", "controller rate must be at least the I/O sample rate")
        env_raw = s["envelope"]
        half = cyl.stroke / 2.0 - env_raw["stroke_margin"]
        if half <= 0:
            raise self.fail("envelope.stroke_margin", "margin leaves no usable stroke")
        amp = self.vector("envelope.dof_amplitude", env_raw["dof_amplitude"], 6, "dimensionless")
        if np.any(amp <= 0):
            raise self.fail("envelope.dof_amplitude", "amplitudes must be > 0")
        vmax = np.full(6, valve.rated_flow / cyl.piston_area)
        vmax.setflags(write=False)
        envelope = Envelope(half_stroke=half, max_velocity=vmax,
                            max_acceleration=env_raw["max_acceleration"], dof_amplitude=amp)
        spec_points = []
        for i, pt in enumerate(s["spec"]["points"]):
            where = f"spec.points[{i}]"
            if not isinstance(pt, dict):
                raise self.fail(where, "expected a table {frequency = ..., amplitude = ...}")
            vals = self.table(where, pt, {"frequency": Key("frequency", lo=0.0), "amplitude": Key("length", lo=0.0)})
            spec_points.append(SpecPoint(**vals))
        sensors = Sensors(**s["sensors"])
        hw = s["hardware"]
        nodes = hw["valve_node_ids"]
        if (not isinstance(nodes, list) or len(nodes) != 6
                or not all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 127 for n in nodes)
                or len(set(nodes)) != 6):
            raise self.fail("hardware.valve_node_ids", "expected six distinct CANopen node ids 1..127")
        if hw["valve_profile"] not in VALVE_PROFILES:
            raise self.fail("hardware.valve_profile", f"{hw['valve_profile']!r} is not one of "
                            f"{', '.join(VALVE_PROFILES)}")
        eds = hw["valve_eds"]
        if isinstance(eds, str):
            eds = [eds] * 6 if eds else []
        if (not isinstance(eds, list) or len(eds) not in (0, 6)
                or not all(isinstance(e, str) and e for e in eds)):
            raise self.fail("hardware.valve_eds", "expected an EDS path (for every node) or six, one per "
                            "valve node, relative to the rig file")
        # resolved, not opened: a rig file copied without its EDS still serves the simulator;
        # the can backend reads (and refuses) the EDS before it uses the bus
        eds_paths = tuple((self.src.parent / e).resolve() for e in eds)
        hardware = Hardware(hw["can_interface"], hw["can_channel"], hw["can_bitrate"], tuple(nodes),
                            hw["daq_port"], hw["daq_baudrate"], hw["valve_profile"], eds_paths)
        geo = s["geometry"]
        drives = self.channels("drive", DRIVE_KEYS)
        drive_channels = tuple(DriveChannel(**d) for d in drives)
        legs = sorted(d.leg for d in drive_channels)
        if len(drive_channels) != 6 or legs != [1, 2, 3, 4, 5, 6]:
            raise self.fail("[[drive]]", f"expected six drive channels, one per leg 1..6, got legs {legs}")
        for i, d in enumerate(drive_channels):
            if d.unit != "m":
                raise self.fail(f"drive[{i}].unit", f"drive channels are position setpoints in 'm', got {d.unit!r}")
        sensors_raw = self.channels("sensor", SENSOR_KEYS)
        response: list[SensorChannel] = []
        for i, sr in enumerate(sensors_raw):
            n = np.linalg.norm(sr["direction"])
            if n == 0:
                raise self.fail(f"sensor[{i}].direction", "sensing direction must not be the zero vector")
            if sr["unit"] not in ("m/s^2", "g"):
                raise self.fail(f"sensor[{i}].unit", f"accelerometer unit must be 'm/s^2' or 'g', got {sr['unit']!r}")
            direction = np.asarray(sr["direction"]) / n
            direction.setflags(write=False)
            response.append(SensorChannel(sr["name"], sr["position"], direction, sr["unit"], sr["description"]))
        if not response:
            raise self.fail("[[sensor]]", "at least one response sensor is required")
        names = [c.name for c in drive_channels] + [c.name for c in response]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise self.fail("[[drive]]/[[sensor]]", f"duplicate channel names {dup}")
        rig = Rig(
            name=s["rig"]["name"], description=s["rig"]["description"], source=self.src,
            sample_rate=s["rig"]["sample_rate"], platform=platform, payload=payload,
            home_height=geo["home_height"], base_joints=geo["base_joints"],
            platform_joints=geo["platform_joints"], joint_friction=geo["joint_friction"],
            cylinder=cyl, valve=valve, hydraulics=hyd, controller=ctl, envelope=envelope,
            spec_payload_mass=s["spec"]["payload_mass"], spec=tuple(spec_points), sensors=sensors,
            drive_channels=drive_channels, response_channels=tuple(response), hardware=hardware,
            raw=self.doc, text=self.text,
        )
        self.check_geometry(rig)
        self.check_sensors(rig)
        return rig

    def channels(self, name: str, schema: dict[str, Key]) -> list[dict[str, Any]]:
        raw = self.doc.get(name, [])
        if not isinstance(raw, list):
            raise self.fail(f"[[{name}]]", "must be an array of tables ([[" + name + "]])")
        return [self.table(f"{name}[{i}]", item, schema) for i, item in enumerate(raw)]

    def check_geometry(self, rig: Rig) -> None:
        from shakerlab.kinematics import condition_number, home_lengths

        for label, joints in (("geometry.base_joints", rig.base_joints), ("geometry.platform_joints", rig.platform_joints)):
            d = np.linalg.norm(joints[:, None, :] - joints[None, :, :], axis=-1)
            d[np.diag_indices(6)] = np.inf
            i, j = np.unravel_index(int(np.argmin(d)), d.shape)
            if d[i, j] < 1e-3:
                raise self.fail(label, f"joints {min(i, j) + 1} and {max(i, j) + 1} coincide")
        half = np.array(rig.platform.size) / 2
        outside = np.flatnonzero(np.any(np.abs(rig.platform_joints[:, :2]) > half + 1e-9, axis=1))
        if outside.size:
            raise self.fail("geometry.platform_joints", f"joint {outside[0] + 1} lies outside the {rig.platform.size} m platform")
        lengths = home_lengths(rig)
        spread = float(lengths.max() - lengths.min())
        if spread > 1e-4:
            raise self.fail(
                "geometry.home_height",
                f"legs are not all at mid-stroke at home: lengths {np.round(lengths, 4).tolist()} m differ by {spread:.3g} m",
            )
        cyl = rig.cylinder
        min_closed = cyl.stroke + 2 * (cyl.dead_volume / cyl.piston_area)
        if lengths.min() - cyl.stroke / 2 < min_closed * 0.5:
            raise self.fail("geometry.home_height", "legs are too short for the cylinder stroke")
        try:
            cond = float(condition_number(rig))
        except np.linalg.LinAlgError:
            cond = math.inf
        if not math.isfinite(cond) or cond > 1e4:
            raise self.fail("geometry", f"the Jacobian is singular at home (condition number {cond:.3g})")

    def check_sensors(self, rig: Rig) -> None:
        from shakerlab.sensors import sensor_matrix

        s = np.linalg.svd(sensor_matrix(rig), compute_uv=False)
        if len(rig.response_channels) >= 6 and s[min(5, len(s) - 1)] < 1e-6 * s[0]:
            raise self.fail("[[sensor]]", "sensor layout cannot resolve the six rigid-body accelerations")
