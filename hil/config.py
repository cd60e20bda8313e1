"""Load and validate the TOML configuration of a leg (or of a one-actuator test stand).

One frozen model per TOML table, validated on load: an unknown key, a wrong type, a missing
file or an impossible value raises `ConfigError`, whose one-line message names the file, the
key and what was expected. Units are in the key names (SI). Paths are relative to the file.

The loaded `Config` is plain data; `Config.motor_specs()` turns the joint map and the actuator
catalogue into the `drivers.motor.MotorSpec`s the bus uses (drivers never read TOML).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, field_validator, model_validator


def config_dir(package: Path = Path(__file__).resolve().parent) -> Path:
    """The configs: config/ of the source tree the package lies in, else the copy a wheel
    installs beside it (hil/_config: CMakeLists.txt)."""
    tree = package.parent / "config"
    return tree if (tree / "leg.toml").is_file() else package / "_config"


CONFIG_DIR = config_dir()
DEFAULT_CONFIG = CONFIG_DIR / "leg.toml"

G = 9.81  # m/s^2, the one value of g used by planner, controller and emulator


class ConfigError(ValueError):
    """A configuration that cannot be used. The message is one line: file, key, what is wrong."""


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def _array_to_tuple(v):
    """TOML arrays arrive as lists; strict validation of the elements still applies."""
    return tuple(v) if isinstance(v, list) else v


def Array(item):  # noqa: N802 - reads like a type in the tables below
    return Annotated[tuple[item, ...], BeforeValidator(_array_to_tuple)]


PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]


# --- actuator catalogue ----------------------------------------------------------------------

class Actuator(_Table):
    """One actuator model at one firmware version (config/actuators.toml): the keys every
    protocol has; its protocol adds its own (``Protocol.actuator_keys``: the MIT packing ranges,
    the ODrive firmware version, ...), validated as strictly (``actuator_model``)."""

    description: str = ""
    protocol: str                                   # a registered protocol (drivers.protocols)
    internal_gear_ratio: PositiveFloat = 1.0
    torque_constant_Nm_per_A: PositiveFloat
    peak_torque_Nm: PositiveFloat
    continuous_torque_Nm: PositiveFloat
    rotor_inertia_kg_m2: NonNegFloat = 0.0
    # the electrical model (emulator): the drive's supply, the winding, the current it trips at.
    # Back-EMF constant = torque constant (SI). None: no voltage limit (the torque-speed curve is flat).
    supply_voltage_V: PositiveFloat | None = None
    phase_resistance_ohm: PositiveFloat | None = None   # None: emulator.winding_resistance_ohm
    trip_current_A: PositiveFloat | None = None         # None: emulator.max_current_A

    @property
    def plugin(self):
        """The protocol's plug-in class (drivers.protocols)."""
        from drivers.protocols import get_protocol

        return get_protocol(self.protocol)

    def spec_fields(self) -> dict[str, Any]:
        """The MotorSpec keywords this actuator gives (its protocol decides which)."""
        return self.plugin.spec_fields(self.model_dump())

    def command_torque_max_Nm(self) -> float | None:
        return self.plugin.command_torque_max_Nm(self.model_dump())


_ACTUATOR_MODELS: dict[type, type[Actuator]] = {}


def actuator_model(protocol: str) -> type[Actuator]:
    """The catalogue entry's model for ``protocol``: Actuator's keys and the protocol's own
    (``Protocol.actuator_keys``), its cross-checks (``Protocol.check_actuator``). ProtocolNotFound
    for a name no plug-in has."""
    from pydantic import create_model

    from drivers.protocols import get_protocol

    plugin = get_protocol(protocol)
    model = _ACTUATOR_MODELS.get(plugin)
    if model is None:
        keys = {k: (typ, ... if default is ... else default) for k, (typ, default) in plugin.actuator_keys.items()}

        def check(self):
            plugin.check_actuator(self.model_dump())
            return self

        model = create_model(f"Actuator_{plugin.name}", __base__=Actuator,
                             __validators__={"_protocol_checks": model_validator(mode="after")(check)}, **keys)
        _ACTUATOR_MODELS[plugin] = model
    return model


# --- the leg ---------------------------------------------------------------------------------

class Robot(_Table):
    urdf: str
    actuators: str = "actuators.toml"
    body_joint: str | None = None      # None: a test stand with no floating body
    foot_frame: str | None = None      # None: no ground contact
    locked_joints: Array(str) = ()
    flywheel_kg_m2: NonNegFloat = 0.0  # test stands: extra inertia on the output shaft
    foot_stiffness_N_per_m: NonNegFloat = 0.0  # foot pad + ground, as the controller assumes it (0: rigid)


class Bus(_Table):
    interface: str = "socketcan"
    bitrate: Annotated[int, Field(gt=0)] = 1_000_000
    # CAN FD's data phase (bit-rate switch); None: FD frames, if any, at the nominal bitrate.
    # Like bitrate, what the interface is set to (ip link ... dbitrate), not set by hil.
    data_bitrate: Annotated[int, Field(gt=0)] | None = None


class Joint(_Table):
    name: str
    channel: str
    motor_id: Annotated[int, Field(ge=0, le=0x7FF)]
    actuator: str
    gear_ratio: PositiveFloat = 1.0
    direction: Literal[1, -1] = 1
    zero_offset_rad: float = 0.0
    q_min_rad: float
    q_max_rad: float
    qdot_max_rad_s: PositiveFloat
    tau_max_Nm: PositiveFloat
    kp_max_Nm_per_rad: NonNegFloat
    kd_max_Nm_s_per_rad: NonNegFloat
    damping_kd_Nm_s_per_rad: NonNegFloat
    master_id: Annotated[int, Field(ge=0, le=0x7FF)] = 0

    @model_validator(mode="after")
    def _limits(self) -> "Joint":
        if not self.q_min_rad < self.q_max_rad:
            raise ValueError(f"q_min_rad ({self.q_min_rad}) must be less than q_max_rad ({self.q_max_rad})")
        if self.damping_kd_Nm_s_per_rad > self.kd_max_Nm_s_per_rad:
            raise ValueError("damping_kd_Nm_s_per_rad must not exceed kd_max_Nm_s_per_rad")
        return self


class Control(_Table):
    rate_Hz: PositiveFloat = 1000.0
    reply_timeout_s: PositiveFloat = 0.0008
    watchdog_cycles: Annotated[int, Field(ge=1)] = 10
    reply_loss_window_cycles: Annotated[int, Field(ge=1)] = 200           # hil.run.LinkMonitor ...
    max_reply_loss_fraction: Annotated[float, Field(gt=0, le=0.5)] = 0.10  # ... stops above this share
    max_overrun_cycles: Annotated[int, Field(ge=1)] = 20
    safe_stop_damp_s: Annotated[float, Field(ge=0, le=30)] = 5.5   # bench/bench_safe_stop.py
    overspeed_tolerance: Annotated[float, Field(ge=0)] = 1.2   # drivers.safety.SafetyConfig's

    @model_validator(mode="after")
    def _timeout(self) -> "Control":
        if self.reply_timeout_s >= 1.0 / self.rate_Hz:
            raise ValueError(f"reply_timeout_s ({self.reply_timeout_s}) must be shorter than the period 1/rate_Hz")
        return self

    @field_validator("overspeed_tolerance")
    @classmethod
    def _overspeed(cls, v: float) -> float:
        if 0 < v < 1:
            raise ValueError(f"overspeed_tolerance ({v}) must be 0 (off) or >= 1: "
                             f"below 1 a joint trips inside its own qdot_max_rad_s")
        return v


Pair = Annotated[tuple[float, float], BeforeValidator(_array_to_tuple)]


class Impedance(_Table):
    K_p_N_per_m: Pair = (4000.0, 8000.0)
    K_d_N_s_per_m: Pair = (300.0, 600.0)
    flight_K_p_N_per_m: Pair = (3000.0, 3000.0)   # the leg alone, foot in the air
    flight_K_d_N_s_per_m: Pair = (50.0, 150.0)


class JointControl(_Table):
    k_pr: Annotated[float, Field(ge=0, le=5)] = 0.3
    k_pq_Nm_per_rad: Array(float) = ()
    k_dq_Nm_s_per_rad: Array(float) = ()
    torque_mode: bool = False


class Stiff(_Table):
    k_pq_Nm_per_rad: Array(float) = ()
    k_dq_Nm_s_per_rad: Array(float) = ()
    # stiff-buffered: () = about critical damping of the leg at touchdown (hil.hop), capped at
    # each joint's kd_max_Nm_s_per_rad; or one value per joint (at most that limit)
    buffered_k_dq_Nm_s_per_rad: Array(Annotated[float, Field(ge=0)]) = ()


class Kalman(_Table):
    driver_lag_s: NonNegFloat = 0.0004
    implementation: Literal["scalar", "filterpy"] = "scalar"
    tau_process_noise_Nm: PositiveFloat = 3.0
    tau_measurement_noise_Nm: PositiveFloat = 6.0


Duration = Union[PositiveFloat, Literal["auto"]]


class Hop(_Table):
    h0_m: PositiveFloat = 0.68
    h1_m: PositiveFloat = 0.46
    h2_m: PositiveFloat = 0.90
    v1_m_s: PositiveFloat = 2.0
    landing_a0_m_s2: float = G
    order: Annotated[int, Field(ge=5, le=11)] = 5
    descent_s: Duration = "auto"
    push_s: Duration = "auto"
    landing_s: Duration = "auto"
    stand_s: NonNegFloat = 0.5
    hops: Annotated[int, Field(ge=1)] = 1
    touchdown_foot_speed_m_s: NonNegFloat = 0.0   # hil.hop: touchdown from the foot's speed too (0: off)

    @model_validator(mode="after")
    def _heights(self) -> "Hop":
        if not self.h1_m < self.h0_m:
            raise ValueError(f"h1_m ({self.h1_m}) must be below h0_m ({self.h0_m}): P2 is the lowest point")
        if not self.h0_m < self.h2_m:
            raise ValueError(f"h2_m ({self.h2_m}) must be above h0_m ({self.h0_m}): take-off extends the leg")
        return self


class Bringup(_Table):
    """From wherever the leg lies to standing at h0 (hil.bringup, hil.sequence)."""

    qdot_max_rad_s: PositiveFloat = 0.5         # peak joint speed of the move to the start pose
    tau_max_Nm: PositiveFloat = 150.0           # torque bound of that move, per joint
    k_p_Nm_per_rad: Array(float) = ()           # the move's joint stiffness (default 300 each)
    k_d_Nm_s_per_rad: Array(float) = ()         # ... and damping (default 12 each)
    min_move_s: PositiveFloat = 1.0
    pose_tolerance_rad: PositiveFloat = 0.05    # the move is done when every joint is this close
    settle_timeout_s: PositiveFloat = 2.0       # ... within this long after its planned end
    reach_speed_m_s: PositiveFloat = 0.1        # peak speed of the leg extending to find the ground
    contact_extension_m: PositiveFloat = 0.04   # ... up to this far beyond hop.h0_m, else: no ground
    load_s: PositiveFloat = 1.5                 # the body's weight moved onto the leg over this long
    lift_m: PositiveFloat = 0.02                # then the body lifted this far off the rig (hil.sequence) ...
    lift_s: PositiveFloat = 1.0                 # ... over this long ...
    lift_force_max_fraction: Annotated[float, Field(ge=1, le=3)] = 1.5   # ... eq. 11's weight share up to this
    weigh_s: PositiveFloat = 0.3                # ... then held, weighed, this long
    stand_speed_max_m_s: Annotated[float, Field(gt=0, le=1)] = 0.25   # peak body speed standing up to h0

    @model_validator(mode="after")
    def _gains(self) -> "Bringup":
        for key in ("k_p_Nm_per_rad", "k_d_Nm_s_per_rad"):
            if any(not x > 0 for x in getattr(self, key)):
                raise ValueError(f"{key}: the move's gains must be > 0 (it bounds the torque through them)")
        return self


class Lowering(_Table):
    """After the last hop: the body down to its rest, then the weight off the leg."""

    rest_height_m: PositiveFloat = 0.30         # the body's rest: the stand's stop (or the leg's own rest)
    speed_max_m_s: Annotated[float, Field(gt=0, le=0.5)] = 0.25   # peak body speed on the way down
    unload_s: PositiveFloat = 1.0               # the weight taken off the leg over this long
    # the leg's damping (x, z) on the way down and in the unload; () = the stance's [impedance] K_d.
    # The folded leg maps K_d to large joint damping on a small inertia: see config/leg.toml
    K_d_N_s_per_m: Annotated[tuple[float, float], BeforeValidator(_array_to_tuple)] | tuple[()] = ()


class _File(_Table):
    robot: Robot
    bus: Bus = Bus()
    joints: Array(Joint)
    control: Control = Control()
    impedance: Impedance = Impedance()
    joint_control: JointControl = JointControl()
    stiff: Stiff = Stiff()
    kalman: Kalman = Kalman()
    hop: Hop = Hop()
    bringup: Bringup = Bringup()
    lowering: Lowering = Lowering()
    # [emulator] is the emulator's table: its schema and checks are sim_backend's
    # (sim_backend.config); here it is kept as it stands, and the controller never reads it
    emulator: dict[str, Any] = {}

    @field_validator("joints")
    @classmethod
    def _some_joints(cls, v: tuple[Joint, ...]) -> tuple[Joint, ...]:
        if not v:
            raise ValueError("at least one [[joints]] entry is required")
        return v


@dataclass(frozen=True)
class Config:
    """A validated configuration: the tables of the file, the catalogue, and resolved paths."""

    path: Path
    robot: Robot
    bus: Bus
    joints: tuple[Joint, ...]
    control: Control
    impedance: Impedance
    joint_control: JointControl
    stiff: Stiff
    kalman: Kalman
    hop: Hop
    bringup: Bringup
    lowering: Lowering
    emulator: dict[str, Any]          # [emulator] as read: sim_backend.config.emulator_config validates it
    actuators: dict[str, Actuator]
    urdf_path: Path

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(j.channel for j in self.joints))

    def actuator(self, joint: Joint) -> Actuator:
        return self.actuators[joint.actuator]

    def motor_specs(self, channel_map: dict[str, str] | None = None) -> list:
        """The joint map as `drivers.motor.MotorSpec`s, in joint order.

        `channel_map` renames buses (e.g. {"can0": "vcan0"}) so one config runs a real leg or an
        emulated one; a single `-c CHANNEL` maps every bus of a one-bus leg onto it.
        """
        from drivers.motor import JointLimits, MotorSpec

        specs = []
        for j in self.joints:
            a = self.actuator(j)
            limits = JointLimits(
                q_min_rad=j.q_min_rad, q_max_rad=j.q_max_rad, qdot_max_rad_s=j.qdot_max_rad_s,
                tau_max_Nm=j.tau_max_Nm, kp_max_Nm_per_rad=j.kp_max_Nm_per_rad,
                kd_max_Nm_s_per_rad=j.kd_max_Nm_s_per_rad)
            channel = (channel_map or {}).get(j.channel, j.channel)
            specs.append(MotorSpec(
                joint=j.name, channel=channel, protocol=a.protocol, motor_id=j.motor_id,
                gear_ratio=j.gear_ratio, direction=j.direction, zero_offset_rad=j.zero_offset_rad,
                master_id=j.master_id, limits=limits, damping_kd_Nm_s_per_rad=j.damping_kd_Nm_s_per_rad,
                **a.spec_fields()))            # the protocol's own (MIT ranges, ODrive firmware, ...)
        return specs


# --- loading ---------------------------------------------------------------------------------

def _loc(loc: tuple) -> str:
    """Pydantic's error location as a TOML key path: joints[1].q_min_rad, [hop].h1_m."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("function-after", "tagged-union", "literal", "float", "constrained-float"):
            continue
        else:
            out += ("." if out else "") + str(part)
    return out


def _one_line(path: Path, err: ValidationError, prefix: str = "") -> str:
    errors = err.errors(include_url=False)
    e = errors[0]
    loc = tuple(p for p in e["loc"] if not (isinstance(p, str) and ("[" in p or p in ("float", "int", "str", "literal['auto']", "constrained-float"))))
    msg = e["msg"].removeprefix("Value error, ")
    if e["type"] == "extra_forbidden":
        msg = "unknown key"
    got = ""
    if e["type"] not in ("missing", "extra_forbidden") and "input" in e and not isinstance(e["input"], dict):
        got = f" (got {e['input']!r})"
    more = f" [and {len(errors) - 1} more]" if len(errors) > 1 else ""
    where = _loc(loc) if loc else ""
    where = ".".join(x for x in (prefix, where) if x) or "(top level)"
    return f"{path}: {where}: {msg}{got}{more}"


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a TOML file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text: {e.reason}") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from None


def _load_catalogue(path: Path) -> dict[str, Actuator]:
    raw = _read_toml(path)
    out: dict[str, Actuator] = {}
    for name, table in raw.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: {name}: expected a table [\"{name}\"] describing an actuator")
        proto = table.get("protocol")
        try:
            model = actuator_model(proto) if isinstance(proto, str) else Actuator
        except LookupError as e:              # ProtocolNotFound: names the known ones
            raise ConfigError(f"{path}: [\"{name}\"].protocol: {e}") from None
        try:
            out[name] = model(**table)
        except ValidationError as e:
            raise ConfigError(_one_line(path, e, prefix=f'["{name}"]')) from None
        except TypeError as e:
            raise ConfigError(f"{path}: [\"{name}\"]: {e}") from None
    return out


def load_config(path: str | Path | None = None) -> Config:
    """Load, validate and cross-check a config file. Raises ConfigError (one line) on any problem."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    raw = _read_toml(path)
    try:
        f = _File(**raw)
    except ValidationError as e:
        raise ConfigError(_one_line(path, e)) from None
    except TypeError as e:  # a key that is not a valid identifier for the model
        raise ConfigError(f"{path}: {e}") from None

    return _build(path, f)


def _build(path: Path, f: "_File", actuators: dict[str, Actuator] | None = None) -> Config:
    """The Config of validated tables: the catalogue read (unless given), every cross-check."""
    base = path.resolve().parent
    urdf_path = base / f.robot.urdf
    if not urdf_path.is_file():
        raise ConfigError(f"{path}: robot.urdf: file not found: {urdf_path}")
    cat_path = base / f.robot.actuators
    if not cat_path.is_file():
        raise ConfigError(f"{path}: robot.actuators: file not found: {cat_path}")
    if actuators is None:
        actuators = _load_catalogue(cat_path)

    seen: dict[tuple[str, int], str] = {}
    for i, j in enumerate(f.joints):
        key = f"joints[{i}]"
        if j.actuator not in actuators:
            known = ", ".join(sorted(actuators))
            raise ConfigError(f"{path}: {key}.actuator: unknown actuator {j.actuator!r} (catalogue {cat_path.name} has: {known})")
        if (j.channel, j.motor_id) in seen:
            raise ConfigError(f"{path}: {key}.motor_id: ID {j.motor_id} on {j.channel} is already used by joint {seen[(j.channel, j.motor_id)]!r}")
        seen[(j.channel, j.motor_id)] = j.name
        if j.motor_id == j.master_id:
            raise ConfigError(f"{path}: {key}.motor_id: {j.motor_id} equals the master (reply) ID")
        a = actuators[j.actuator]
        wire_max = a.command_torque_max_Nm()          # the protocol's command range, if any
        joint_tau_range = (a.peak_torque_Nm if wire_max is None else wire_max) * j.gear_ratio
        if j.tau_max_Nm > joint_tau_range + 1e-9:
            raise ConfigError(f"{path}: {key}.tau_max_Nm: {j.tau_max_Nm} exceeds what actuator {j.actuator!r} can command at this joint ({joint_tau_range:g} N*m)")
    n = len(f.joints)
    for table, key in (("joint_control", "k_pq_Nm_per_rad"), ("joint_control", "k_dq_Nm_s_per_rad"),
                       ("stiff", "k_pq_Nm_per_rad"), ("stiff", "k_dq_Nm_s_per_rad"),
                       ("bringup", "k_p_Nm_per_rad"), ("bringup", "k_d_Nm_s_per_rad")):
        v = getattr(getattr(f, table), key)
        if v and len(v) != n:
            raise ConfigError(f"{path}: {table}.{key}: expected {n} values (one per joint), got {len(v)}")
        if any(not math.isfinite(x) or x < 0 for x in v):
            raise ConfigError(f"{path}: {table}.{key}: gains must be finite and >= 0, got {list(v)}")

    cfg = Config(path=path, robot=f.robot, bus=f.bus, joints=f.joints, control=f.control,
                 impedance=f.impedance, joint_control=f.joint_control, stiff=f.stiff,
                 kalman=f.kalman, hop=f.hop, bringup=f.bringup, lowering=f.lowering, emulator=f.emulator, actuators=actuators,
                 urdf_path=urdf_path)
    _check_against_model(cfg)
    return cfg


TABLES = ("robot", "bus", "control", "impedance", "joint_control", "stiff", "kalman", "hop", "bringup",
          "lowering", "emulator")
FOREIGN_TABLES = ("emulator",)     # kept as read; their schema is another layer's (sim_backend.config)


def with_values(cfg: Config, values: dict[str, Any]) -> Config:
    """``cfg`` with dotted keys set (``hop.v1_m_s``, ``impedance.K_p_N_per_m``,
    ``joints.knee.tau_max_Nm``) and validated again as a file would be, every cross-check
    included. ConfigError (one line, naming the key) otherwise. The ``emulator.*`` keys are the
    emulator's: ``sim_backend.config.with_values`` sets them (and these)."""
    import copy

    data: dict[str, Any] = {t: getattr(cfg, t).model_dump() for t in TABLES if t not in FOREIGN_TABLES}
    data.update({t: copy.deepcopy(getattr(cfg, t)) for t in FOREIGN_TABLES})
    data["joints"] = [j.model_dump() for j in cfg.joints]
    made: set[int] = set()
    for key, value in values.items():
        if key.strip().split(".")[0] in FOREIGN_TABLES:
            raise ConfigError(f"{cfg.path}: {key}: [{key.strip().split('.')[0]}] is the emulator's table: "
                              f"sim_backend.config.with_values sets its keys")
        set_dotted(data, key, value, made, where=f"{cfg.path}: ")
    try:
        f = _File(**data)
    except ValidationError as e:
        raise ConfigError(_one_line(cfg.path, e)) from None
    return _build(cfg.path, f, cfg.actuators)


def set_dotted(data: dict, key: str, value: Any, made: set[int], *, where: str = "",
               error: type[ConfigError] = ConfigError) -> None:
    """Set ``key`` (dotted: ``hop.v1_m_s``, ``joints.<name>.<key>``, ``emulator.plant.links.<link>.
    <key>``) in ``data``, tables as ``model_dump()`` gives them (validate them after). A plant link
    or joint not yet listed gets a table of its own (its defaults); ``made`` collects those (one
    set per call of several keys). ``error`` (its message prefixed by ``where``) names the key
    when a table or key does not exist."""
    parts = key.strip().split(".")
    if parts[0] not in data:
        raise error(f"{where}{key}: unknown table {parts[0]!r} (tables: {', '.join(TABLES)}, joints)")
    if parts[0] == "joints" and len(parts) == 3:      # joints.<name>.<key>: the joint by name
        names = [j["name"] for j in data["joints"]]
        if parts[1] not in names:
            raise error(f"{where}{key}: no joint {parts[1]!r} (joints: {', '.join(names)})")
        node, last = data["joints"][names.index(parts[1])], parts[2]
    else:
        node = data
        for i, part in enumerate(parts[:-1]):
            nxt = node.get(part) if isinstance(node, dict) else None
            if nxt is None and isinstance(node, dict) and i >= 1 and parts[i - 1] in ("links", "joints"):
                nxt = node[part] = {}              # a plant link or joint not yet listed: its defaults
                made.add(id(nxt))
            if not isinstance(nxt, dict):
                what = "the emulator is the controller's mirror (no [emulator.plant])" \
                    if parts[:i + 1] == ["emulator", "plant"] else "no such table"
                raise error(f"{where}{key}: {'.'.join(parts[:i + 1])}: {what}")
            node = nxt
        last = parts[-1]
    if last not in node and id(node) not in made:
        raise error(f"{where}{key}: unknown key (in {'.'.join(parts[:-1]) or 'the file'}: "
                    f"{', '.join(sorted(node))})")
    node[last] = value


def _check_against_model(cfg: Config) -> None:
    """Cross-checks that need the URDF: joint names exist, the hop fits the leg's reach."""
    from hil.model import ModelError, load_model

    try:
        model = load_model(cfg)
    except ModelError as e:
        raise ConfigError(f"{cfg.path}: {e}") from None
    if model.has_foot:
        reach = model.reach_m
        if cfg.hop.h2_m >= reach:
            raise ConfigError(f"{cfg.path}: hop.h2_m: {cfg.hop.h2_m} m is beyond the leg's reach ({reach:.3f} m, thigh + shank)")
        shortest = abs(model.l1_m - model.l2_m)
        if not shortest < cfg.lowering.rest_height_m < cfg.hop.h0_m:
            raise ConfigError(f"{cfg.path}: lowering.rest_height_m: {cfg.lowering.rest_height_m} m must lie between "
                              f"the folded leg ({shortest:.3f} m) and the stand height hop.h0_m ({cfg.hop.h0_m} m)")
        import numpy as np

        for key, length in (("hop.h0_m", cfg.hop.h0_m), ("lowering.rest_height_m", cfg.lowering.rest_height_m)):
            q = model.inverse_kinematics(np.array([0.0, -length]))
            for j, qj in zip(cfg.joints, q):
                if not j.q_min_rad <= qj <= j.q_max_rad:
                    raise ConfigError(f"{cfg.path}: {key}: standing at {length} m needs {j.name} = {qj:.3f} rad, "
                                      f"outside its soft limits [{j.q_min_rad}, {j.q_max_rad}]")
        for i, j in enumerate(cfg.joints):
            lo, hi = model.urdf_limits_rad(j.name)
            if j.q_min_rad < lo - 1e-9 or j.q_max_rad > hi + 1e-9:
                raise ConfigError(f"{cfg.path}: joints[{i}]: soft limits [{j.q_min_rad}, {j.q_max_rad}] rad lie outside the URDF's hard limits [{lo}, {hi}] of {j.name!r}")
