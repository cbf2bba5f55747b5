"""Robot profile schema (DESIGN §2): pydantic v2 models, unknown keys are errors.

Per-winch data lives in ``winch_defaults`` and may be overridden per cable under
``cables[i].winch`` (deep merge, cable wins). Dimension rules that depend on the motion
pattern (anchors, COM, gravity, poses) are checked in :mod:`gateway.profile.loader`, which is
the one entry point that turns YAML into a :class:`Robot`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from gateway.model.pose import MotionPattern
from gateway.telemetry.endpoints import check_endpoint

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Platform(Strict):
    motion_pattern: MotionPattern
    mass_kg: Positive
    com_m: list[float] | None = None
    """Centre of mass in the platform frame; default the origin."""
    inertia_kg_m2: list[float] | list[list[float]] | float | None = None
    """3R3T: principal moments [Ixx, Iyy, Izz] or a 3×3 matrix; 1R2T: Izz; point mass: none."""


class CableMaterial(Strict):
    kind: Literal["hmpe", "steel", "aramid", "polyester", "other"] = "hmpe"
    youngs_modulus_Pa: Positive = 60e9
    diameter_m: Positive = 0.004
    density_kg_m3: Positive = 975.0
    breaking_load_N: Positive = 15000.0
    reference_temperature_C: float = 20.0
    dE_dT_Pa_per_K: float = -0.3e9
    """HMPE loses stiffness as it warms (about −0.5 %/K); steel about −0.03 %/K."""


class GuideWrap(Strict):
    wrap_angle_rad: NonNegative
    friction_coefficient: NonNegative


class MotionLimits(Strict):
    """Cable-space limits for pretension and jog (per cable)."""

    velocity_m_s: Positive = 0.5
    acceleration_m_s2: Positive = 2.0
    jerk_m_s3: Positive = 20.0


class MonitorThresholds(Strict):
    """Per-cable thresholds of the redundancy monitors (DESIGN §4)."""

    tension_margin_N: NonNegative = 2.0
    snag_margin_N: NonNegative = 50.0
    slip_m: Positive = 0.003
    creep_warn_m_per_h: Positive = 0.002
    loadcell_torque_disagreement_N: Positive = 30.0
    encoder_disagreement_rad: Positive = 0.01
    fk_residual_m: Positive = 0.005
    layering_fraction_of_pitch: Positive = 0.5
    load_cell_noise_N: NonNegative = 0.5
    """1σ noise of the load cell (datasheet); the band takes 4σ."""
    length_tracking_error_m: NonNegative = 1.0e-4
    """Largest error of the cable length the cycle can hold in motion (servo following,
    setpoint sampling, geometry errors the tension loop has not yet absorbed): times the
    cable stiffness EA/L it is the stiffness part of the tension-tracking band."""


class Winch(Strict):
    """Drum, gearbox, sensors and cable of one winch. Defaults: a small lab winch."""

    drum_radius_m: Positive = 0.05
    groove_pitch_m: Positive = 0.005
    gear_ratio: Positive = 10.0
    """Motor turns per drum turn."""
    motor_encoder_bits: Annotated[int, Field(ge=8, le=32)] = 17
    drum_encoder_bits: Annotated[int, Field(ge=8, le=32)] = 20
    level_wind_pitch_m: Positive = 0.005
    """Level-wind carriage travel per drum turn."""
    level_wind_lead_m: Positive = 0.005
    """Level-wind carriage travel per level-wind motor turn (lead screw)."""
    level_wind_encoder_bits: Annotated[int, Field(ge=8, le=32)] = 17
    rated_torque_Nm: Positive = 3.0
    """Winch motor rated torque: the unit (‰) of CiA 402 torque objects."""
    level_wind_rated_torque_Nm: Positive = 0.5
    load_cell_range_N: Positive = 3000.0
    load_cell_offset_N: float = 0.0
    """The cell reads m = gain·t + offset (a calibration file sets both, see
    :mod:`gateway.profile.calibration`); the gateway uses t = (m − offset)/gain."""
    load_cell_gain: Positive = 1.0
    inertia_kg_m2: Positive = 2.2e-4
    """Motor rotor plus drum reflected through the gear (J_m + J_d/g²), for the torque
    feed-forward and the torque-derived tension."""
    material: CableMaterial = CableMaterial()
    routing: list[GuideWrap] = []
    limits: MotionLimits = MotionLimits()
    monitors: MonitorThresholds = MonitorThresholds()


class CableCan(Strict):
    bus: str | None = None
    """Name of a bus in ``can.buses``; default the first bus."""
    node_id: Annotated[int, Field(ge=1, le=127)] | None = None
    """Winch drive node; default cable index + 1."""
    level_wind_node_id: Annotated[int, Field(ge=1, le=127)] | None = None
    """Level-wind drive node; default cable index + 1 + number of cables."""


class Cable(Strict):
    name: str = Field(min_length=1)
    base_anchor_m: list[float]
    platform_anchor_m: list[float]
    tension_limits_N: list[float] | None = None
    winch: Winch = Winch()
    can: CableCan = CableCan()


class CanBus(Strict):
    name: str = Field(min_length=1)
    url: str = Field(min_length=1)
    bitrate: Annotated[int, Field(ge=10_000, le=1_000_000)] = 1_000_000
    data_bitrate: Annotated[int, Field(ge=10_000, le=12_000_000)] | None = None
    """CAN FD data-phase bit rate; set it to use FD on this bus."""


class CanTopology(Strict):
    protocol: Literal["cia402", "odrive"] = "cia402"
    cycle_rate_hz: Annotated[float, Field(gt=0, le=10_000)] = 100.0
    max_bus_share: Annotated[float, Field(gt=0, le=1)] = 0.7
    """Largest share of the cycle period the worst-case frames of a bus may take."""
    slow_status_every: Annotated[int, Field(ge=1, le=1000)] = 10
    """Each node sends its slow status (velocity, mode, error code) every k-th cycle."""
    heartbeat_period_s: Annotated[float, Field(gt=0, le=10)] = 0.1
    """Producer heartbeat of every drive; silence for 1.5× this is a lost node."""
    extrapolation_s: Annotated[float, Field(ge=0, le=1)] = 0.05
    """Time a drive runs its CSP target on at the last rate after its interpolation period
    when no SYNC comes (then it holds; 0: it holds at once). The emulated drives do this;
    the cycle runs its command on to a late SYNC and delays its plans after missed ticks
    by the rest, so that motion resumes where the drives are. A hold mid-move stops every
    motor at once while the platform moves on: k·v·T on stiff cables, 100–250 N on
    room-4x4x3 after a 25 ms stall at 0.5 m/s, every cable slack or at 300–1100 N on
    IPAnema after a 13 ms stall at 1 kHz. A time, not a count of periods (10 periods were
    10 ms at 1 kHz): 50 ms rides out the stalls of a loaded machine (a collection,
    another process on the core) at any rate; a gateway that is gone leaves the drives
    running on this long before they hold, the same as ``feedback_timeout_s``."""
    feedback_timeout_s: Annotated[float, Field(gt=0, le=1)] = 0.05
    """An axis whose feedback frames stay away this long (in whole ticks, at least 2)
    faults: the cycle is blind on it. The drives hold their last segment meanwhile. A
    served link (python-can-remote over loopback, a loaded 2-core machine) delivers frames
    15–30 ms late at times: that is a slow link, not a lost drive; a lost node is also
    found by its heartbeat (1.5 × heartbeat_period_s)."""
    feedback_latency_ticks: Literal[0, 1] | None = None
    """0: each tick waits for the TPDOs answering its own SYNC; 1: it uses those that
    answered the previous SYNC (one period older, no wait), for links whose round trip does
    not fit in a period; unset: 1 on remote: buses (python-can-remote, ~1–1.5 ms), else 0.
    CiA 402 only."""
    eds: str = "eds/winch-drive.eds"
    """CiA 402 drive EDS: relative to the profile file, else to the shipped profiles folder
    (the loader makes it absolute and checks it exists)."""
    buses: list[CanBus] = Field(default=[CanBus(name="can0", url="virtual:can0")], min_length=1)

    @model_validator(mode="after")
    def _latency_for_cia402(self) -> CanTopology:
        if self.protocol == "odrive" and self.feedback_latency_ticks:
            raise ValueError(
                "feedback_latency_ticks: 1 needs protocol cia402 (the odrive driver always "
                "waits for its own cycle's answers)"
            )
        return self

    @model_validator(mode="before")
    @classmethod
    def _odrive_holds(cls, data: Any) -> Any:
        """An ODrive holds its last input position when no new one comes: the cycle's
        model of the drives (:mod:`gateway.interpolation`) must not run it on (unset,
        ``extrapolation_s`` is 0 for it)."""
        if not isinstance(data, dict) or data.get("protocol") != "odrive":
            return data
        given = data.get("extrapolation_s")
        if given is None:
            return {**data, "extrapolation_s": 0.0}
        if isinstance(given, int | float) and given != 0:
            raise ValueError(
                f"extrapolation_s: {given:g} s with protocol odrive: an ODrive holds its last "
                "input position when no new one comes (give 0 or leave it out)"
            )
        return data


class PoseLimits(Strict):
    """Pose-space limits of moves (ruckig), for the translation and the rotation axes."""

    linear_velocity_m_s: Positive = 0.5
    linear_acceleration_m_s2: Positive = 1.0
    linear_jerk_m_s3: Positive = 10.0
    angular_velocity_rad_s: Positive = 0.5
    angular_acceleration_rad_s2: Positive = 1.0
    angular_jerk_rad_s3: Positive = 10.0


class TensionFeedback(Strict):
    """Admittance on the length setpoint: dΔL/dt = gain·(t_measured − t_desired) (a cable
    pulling harder than planned pays out), |ΔL| ≤ limit. Gain 0 turns it off."""

    gain_m_per_N_s: NonNegative = 0.0
    limit_m: NonNegative = 0.005
    scope: Literal["auto", "full", "position", "internal"] = "auto"
    """full: every tension to the distribution, so the tensions place the platform;
    internal: only the internal force, so the lengths place it; position: the internal
    force and the moments, so the lengths place its position and the tensions its
    orientation; auto: per pose direction, whichever the anchor survey and the sensors
    leave nearer the target at home (:mod:`gateway.model.holding`; `profile check` says
    which)."""


class Control(Strict):
    """How the cycle runs: moves, tension distribution, reactions."""

    move_limits: PoseLimits = PoseLimits()
    distribution: Literal["qp", "closed_form"] = "qp"
    tension_feedback: TensionFeedback = TensionFeedback()
    overrun_policy: Literal["skip", "hold"] = "skip"
    """skip: a late tick skips the missed deadlines and goes on (counted), the running
    plan delayed by the time lost so that setpoints stay continuous; hold: it also stops a
    running move and holds."""
    overload_share: Annotated[float, Field(gt=0, lt=1)] = 0.2
    """A move or jog comes to rest and holds (a warning) when more than this share of the
    ticks of the last 0.5 s overran (:mod:`gateway.overload`): the machine no longer
    holds the rate."""
    tension_headroom_N: NonNegative | None = None
    """The cycle distributes (and checks paths, and ``kin td``/``wfw`` judge) within
    [t_min + h, t_max − h] per cable, h = max(this, band − monitors.tension_margin_N): the
    tension-tracking band (:mod:`gateway.safety.limits`) must fit between the commanded
    floor and the slack threshold t_min − margin. Unset: the band alone decides."""
    pretension_tolerance_N: Positive = 5.0
    """Pretension is done when every cable is within this of its distributed tension."""
    pretension_gain_m_per_N_s: Positive = 2e-4
    """Cable velocity per newton of tension error while pretensioning."""
    pretension_timeout_s: Positive = 20.0
    wfw_margin_warn_N: NonNegative | None = None
    """An accepted target keeps the distribution aimed at the middle of the commanded box
    this far from its limits, for the whole wrench set, and every pose of its path three
    quarters of it (a hysteresis: a target on the contour can be left) with the plan's
    inertial wrench; the monitor warns when the live margin falls below half of it (no
    accepted move gets there). Unset: min(5 N, 1 % of the narrowest tension box)."""
    jog_timeout_s: Positive = 0.5
    """A jog stops unless renewed within this time (dead man)."""
    creep_window_s: Positive = 60.0
    """Time over which the creep estimate fits the trend of each cable's length error."""


DEFAULT_ANGLE_BOUND_RAD = 0.5
"""± this about the home orientation per angle where a profile sets no angle bounds (29°:
the cable pairs of the shipped 6-DoF profiles stay ≥ 0.1 m apart to ±0.5 rad on one axis,
except CoGiRo's crossed pairs, which its profile bounds tighter)."""


class Workspace(Strict):
    """Pose and wrench set for the wrench-feasible workspace (WFW) checks."""

    home_pose: list[float] | None = None
    """Default: the centroid of the base anchors (point masses, zero angles)."""
    payload_kg: NonNegative = 0.0
    """Payload at the COM that may be present or not (gravity wrench ranges over both)."""
    force_range_N: list[NonNegative] | None = None
    """± half-widths of an external force box, one per force axis."""
    moment_range_Nm: list[NonNegative] | None = None
    """± half-widths of an external moment box (3R3T: 3, 1R2T: 1)."""
    bounds_m: list[list[float]] | None = None
    """[[min, max], ...] per position axis: moves and jogs stay inside (and workspace
    maps cover it); default the anchor box."""
    angle_bounds_rad: list[list[float]] | None = None
    """[[min, max], ...] per rotation angle (a, b, c; 1R2T: c): moves and jogs stay
    inside. The WFW alone does not bound them (CoGiRo's yaw was jogged to 3 rad, every pose
    wrench-feasible; cables that would touch on the way are ``cable_clearance_m``'s).
    Default ± :data:`DEFAULT_ANGLE_BOUND_RAD` about the home orientation."""
    cable_clearance_m: NonNegative = 0.01
    """Every two cables' centre lines stay at least their radii plus this apart, at every
    target, path and jog pose (:mod:`gateway.model.clearance`): room for their vibration and
    for the anchors' survey error."""
    min_held_stiffness: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.02
    """A target's slowest held mode may be no less stiff than this share of the home
    pose's (frequency ratio √0.02 = 0.14; :mod:`gateway.model.heldmode`): nearer a
    singularity the platform sways after a move (CoGiRo at 0.11 of home's frequency ended
    in a snag, at 0.16 it held)."""


class Commissioning(Strict):
    """How the commissioning procedures move and measure (DESIGN §8)."""

    parking_m: Positive = 0.005
    """At power-on the platform rests on its parking pose (home) within ± this per axis:
    the prior of the pose that pretension refines from the tensions' equilibrium."""
    parking_rad: Positive = 0.004
    """… and within ± this per angle."""
    anchor_survey_m: NonNegative = 0.003
    """The base anchors are known to ± this per coordinate (the survey's accuracy)."""
    platform_anchor_survey_m: NonNegative = 0.001
    """… and the platform anchors to ± this."""
    homing_box_m: Positive = 0.1
    """At power-on the platform rests within ± this of the home position (per axis)."""
    homing_box_rad: Positive = 0.05
    """… and within ± this of the home orientation (per angle)."""
    excursion_m: Positive = 0.03
    """Homing's tensioned excursions: ± this along each position axis from where it rests."""
    excursion_rad: Positive = 0.03
    """… and ± this about each rotation axis."""
    settle_s: Positive = 0.6
    """Time at rest (tensions within the pretension tolerance) before a pose is measured."""
    average_s: Positive = 0.4
    """Time over which each rest measurement is averaged."""
    calibration_poses: int = Field(default=24, ge=1)
    """Rest poses of a geometric calibration (chosen inside the WFW)."""
    calibration_angle_rad: NonNegative = 0.05
    """Orientation range of the calibration poses around the home orientation (± per angle)."""
    loadcell_poses: int = Field(default=12, ge=1)
    speed_fraction: Annotated[float, Field(gt=0, le=1)] = 0.5
    """Moves between measurement poses at this fraction of the profile's move limits."""
    loadcell_gain_tolerance: Positive = 0.05
    """A load cell whose identified gain is off 1 by more than this is flagged bad."""
    creep_inspect_fraction: Positive = 0.005
    """Cumulative creep beyond this fraction of a cable's length: inspect or replace it."""


class ZenohTls(Strict):
    """zenoh's TLS link (its ``transport/link/tls`` settings): PEM files, relative to the
    profile file."""

    root_ca_certificate: Path | None = None
    """The CA that signed the peer's certificate (a client checks its router with it; with
    ``enable_mtls`` a listener checks its clients)."""
    listen_certificate: Path | None = None
    listen_private_key: Path | None = None
    enable_mtls: bool = False
    """Mutual TLS: a listener accepts only clients with a certificate of its CA."""
    connect_certificate: Path | None = None
    connect_private_key: Path | None = None
    verify_name_on_connect: bool = True

    @model_validator(mode="after")
    def _pairs(self) -> ZenohTls:
        for kind in ("listen", "connect"):
            cert, key = getattr(self, f"{kind}_certificate"), getattr(self, f"{kind}_private_key")
            if (cert is None) != (key is None):
                raise ValueError(f"{kind}_certificate and {kind}_private_key go together")
        if self.enable_mtls and self.root_ca_certificate is None:
            raise ValueError("enable_mtls: needs root_ca_certificate (the CA of the clients)")
        return self


class ZenohAuth(Strict):
    """zenoh's user/password authentication of sessions (``transport/auth/usrpwd``)."""

    user: str | None = None
    password_file: Path | None = None
    """The password (one line), in a file only its owner reads."""
    dictionary_file: Path | None = None
    """A router's accepted ``user:password`` lines."""

    @model_validator(mode="after")
    def _user_has_password(self) -> ZenohAuth:
        if (self.user is None) != (self.password_file is None):
            raise ValueError("user and password_file go together")
        return self


class ZenohSettings(Strict):
    """How this process joins zenoh; by default a peer on loopback (DESIGN §7)."""

    mode: Literal["peer", "client", "router"] | None = None
    """None: what zenoh's ``config_file`` says, else client when connecting to one endpoint
    only (a router routes to its clients, not between peers), peer otherwise."""
    listen: list[str] | None = None
    """None: the command line's (default ``tcp/127.0.0.1:7447`` when nothing connects)."""
    connect: list[str] | None = None
    multicast_scouting: bool = False
    """Off: every link is an endpoint someone wrote down (a config file cannot turn it on)."""
    tls: ZenohTls | None = None
    auth: ZenohAuth | None = None
    config_file: Path | None = None
    """zenoh's own JSON5 configuration, read first (these settings and the command line's
    endpoints go over it)."""

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, value: list[str] | None) -> list[str] | None:
        for endpoint in value or []:
            check_endpoint(endpoint, "zenoh endpoint")
        return value


class Robot(Strict):
    name: str = Field(min_length=1)
    description: str = ""
    platform: Platform
    gravity_m_s2: list[float] | None = None
    tension_limits_N: list[float]
    winch_defaults: Winch = Winch()
    cables: list[Cable] = Field(min_length=1)
    can: CanTopology = CanTopology()
    workspace: Workspace = Workspace()
    control: Control = Control()
    commissioning: Commissioning = Commissioning()
    zenoh: ZenohSettings = ZenohSettings()

    @model_validator(mode="before")
    @classmethod
    def _merge_winch_defaults(cls, data: Any) -> Any:
        """Deep-merge ``winch_defaults`` under each ``cables[i].winch`` (cable keys win).

        Skipped when the defaults are themselves invalid, so that their errors are reported
        once, at ``winch_defaults``.
        """
        if not isinstance(data, dict) or not isinstance(data.get("cables"), list):
            return data
        defaults = data.get("winch_defaults") or {}
        if not isinstance(defaults, dict):
            return data
        try:
            Winch.model_validate(defaults)
        except ValueError:
            return data
        cables = []
        for cable in data["cables"]:
            if isinstance(cable, dict) and isinstance(cable.get("winch", {}), dict):
                cable = {**cable, "winch": deep_merge(defaults, cable.get("winch", {}))}
            cables.append(cable)
        return {**data, "cables": cables}


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Recursive dict merge; values of ``override`` win, nested dicts merge."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged
