"""Seeded, parameterised trial scripts that follow the paper's protocol (Sections IV-V).

Every scenario is a frozen :class:`Scenario`, built by a function of a seed and keyword
parameters (``SCENARIOS[name](seed=..., **params)`` or :func:`make_scenario`). The seed fixes
everything random in the script (drop height and time, the grasp offset, the vibration and the
LED path), so a scenario name plus a seed names one trial exactly.

Every scenario starts with a **sampling** stage in which the robot does nothing (no move, no
grip command, no weight) and the detector learns its noise thresholds (paper Sec. IV-B,
"Sampling Stage"). The paper: "Mechanical vibrations and illumination uncertainties in static
condition are also captured in the sampling process", so in the scenarios with uncertainty the
arm's vibration and the moving LED are already on during sampling (``noise_in_sampling=True``,
the default; ``False`` keeps sampling quiet and starts them after it, this project's protocol
before issue 14).

========================  ====================================================================
``noise``                 static grasp at 5 N per contact, lifted; after sampling the LED on the
                          other arm moves up, down, right, left (Sec. V-B, illumination test)
                          and the compliant arm vibrates; no slip.
``load``                  grasp at 5 N per contact on the table, lift 50 cm at constant speed,
                          hold, drop a 200 g weight from 4-8 cm (Sec. V-A, pre-experiment and
                          load test).
``load-noise``            ``load`` under the moving LED and arm vibration (Sec. V-B, "Detection
                          of actual slips under uncertainty").
``lift-slip``             too little grip while lifting: the fingers slide along the box.
``manipulation``          caging, a 5 cm lift that slips under caging, lift, a fast 0.45 m move
                          at 1 m/s, loading with 200 g, lowering to surface contact, release
                          (Sec. VI-B, Figs. 11-12). Open loop it replays the paper's grip
                          commands (43 %, 63 %, 72 %); a closed-loop run disables them.
========================  ====================================================================
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from evslip.errors import ConfigError
from evslip.sim.ft import FTParams
from evslip.sim.gripper import GripperParams, check_percent
from evslip.sim.illumination import IlluminationConfig, LedConfig
from evslip.sim.scene import SceneParams

#: The paper's static holding force, 5 N per contact (Sec. V-A), in percent of 40 N.
PAPER_HOLD_PERCENT = 12.5
#: Caging: the fingers touch the box with 0.8 N, less than it needs (2 mu F < m g).
CAGING_PERCENT = 2.0


@dataclass(frozen=True)
class Move:
    """A straight move of the gripper base with a trapezoidal speed profile.

    Parameters
    ----------
    start_s:
        When the move starts.
    delta_m:
        Displacement (x, y, z) in metres (world frame: z up, y the grip axis).
    speed_m_s:
        Cruise speed (reached only if the move is long enough).
    accel_m_s2:
        Acceleration and deceleration.
    """

    start_s: float
    delta_m: tuple[float, float, float]
    speed_m_s: float
    accel_m_s2: float = 4.0

    def __post_init__(self) -> None:
        if not (self.speed_m_s > 0 and self.accel_m_s2 > 0 and self.start_s >= 0):
            raise ConfigError(f"Move needs start_s >= 0, speed_m_s > 0, accel_m_s2 > 0: {self!r}")
        if len(self.delta_m) != 3:
            raise ConfigError(f"Move.delta_m must have three components, got {self.delta_m!r}")

    @property
    def distance_m(self) -> float:
        return float(math.sqrt(sum(c * c for c in self.delta_m)))

    def _profile(self) -> tuple[float, float, float]:
        """(ramp time, cruise time, peak speed)."""
        d, v, a = self.distance_m, self.speed_m_s, self.accel_m_s2
        if d * a < v * v:  # triangular: never reaches cruise speed
            v = math.sqrt(d * a)
            return v / a, 0.0, v
        return v / a, (d - v * v / a) / v, v

    @property
    def duration_s(self) -> float:
        t_ramp, t_cruise, _ = self._profile()
        return 2 * t_ramp + t_cruise

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def progress(self, t_s: float) -> tuple[float, float]:
        """Distance travelled and speed along the move at time ``t_s``."""
        d = self.distance_m
        if d == 0.0 or t_s <= self.start_s:
            return 0.0, 0.0
        t_ramp, t_cruise, v = self._profile()
        a = self.accel_m_s2
        tau = t_s - self.start_s
        if tau < t_ramp:
            return 0.5 * a * tau * tau, a * tau
        if tau < t_ramp + t_cruise:
            return 0.5 * a * t_ramp ** 2 + v * (tau - t_ramp), v
        tau_end = 2 * t_ramp + t_cruise
        if tau < tau_end:
            rem = tau_end - tau
            return d - 0.5 * a * rem * rem, a * rem
        return d, 0.0


@dataclass(frozen=True)
class Vibration:
    """Small, seeded, band-limited shaking of the arm's set point (robot compliance, Sec. V-B).

    A sum of ``components`` sinusoids per axis with log-uniform frequencies in ``band_hz`` and
    random phases; the rms displacement of the set point is ``rms_m`` per axis.
    """

    rms_m: float = 0.0
    band_hz: tuple[float, float] = (4.0, 40.0)
    components: int = 8
    start_s: float = 0.0

    def __post_init__(self) -> None:
        if self.rms_m < 0 or not (0 < self.band_hz[0] < self.band_hz[1]) or self.components < 1:
            raise ConfigError(f"invalid Vibration {self!r}")


@dataclass(frozen=True)
class WeightDrop:
    """The experimenter drops the weight (mass in :attr:`SceneParams.weight_mass_kg`).

    ``height_m`` is the gap between the weight's bottom and the box's top at release
    (paper: 4-8 cm); until ``time_s`` the hand holds it there, following the box.
    """

    time_s: float
    height_m: float

    def __post_init__(self) -> None:
        if not (self.time_s >= 0 and self.height_m > 0):
            raise ConfigError(f"invalid WeightDrop {self!r}")


def lighting(led: bool = False, *, led_start_s: float = 0.0, led_period_s: float = 4.0,
             led_distance_m: float = 0.25, flicker: bool = False,
             ambient_lux: float = 300.0) -> IlluminationConfig:
    """The light on the marker, as an :class:`~evslip.sim.illumination.IlluminationConfig`.

    ``led``: the white LED on Baxter's other arm moves up, down, right and left, back and forth
    about the centre (paper Sec. V-B), starting at ``led_start_s``, one four-direction cycle
    per ``led_period_s``, ``led_distance_m`` from the box (paper: 20-25 cm). ``flicker``: 100 Hz
    mains flicker of the ambient light, 10 % deep.
    """
    led_cfg = None
    if led:
        amplitude_mm = LedConfig().amplitude_mm
        # One cycle = four out-and-back excursions of 2 * amplitude each.
        led_cfg = LedConfig(distance_mm=led_distance_m * 1e3, amplitude_mm=amplitude_mm,
                            speed_mm_s=8 * amplitude_mm / led_period_s, start_s=led_start_s)
    return IlluminationConfig(ambient_lux=ambient_lux, led=led_cfg,
                              flicker_hz=100.0 if flicker else 0.0,
                              flicker_depth=0.1 if flicker else 0.0)


@dataclass(frozen=True)
class Phase:
    """A named task phase ``[start_s, end_s)``."""

    name: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Scenario:
    """One trial: the scene, the gripper, the arm's script and the lights. SI units.

    Parameters
    ----------
    name, seed, description:
        Which scenario this is (``SCENARIOS`` key), with which seed, in words.
    duration_s:
        Default length of the trial.
    sampling_s:
        The quiet sampling stage at the start.
    grip_percent:
        Grip command at t = 0 (the force is settled at it before recording starts).
    grip_schedule:
        Scripted grip commands ``(t_s, percent)``. They stand in for the paper's controller in
        open-loop recordings; a closed-loop simulation ignores them.
    release_s:
        When the gripper opens (None: never).
    moves:
        The arm's script, non-overlapping moves of the gripper base.
    vibration:
        Shaking of the arm's set point.
    drop:
        The weight drop (None: the weight stays parked away from the scene).
    start_height_m:
        Start with the box already lifted this high (the pre-experiment lift of Sec. V-A done
        before recording).
    grasp_offset_mm:
        Offset (x along the finger's width, z up) of the box centre from the camera axis.
    lighting:
        The light on the marker (see :func:`lighting`).
    marker_shape, marker_size_mm:
        The marker on the box face (:class:`evslip.sim.marker.MarkerRenderer`).
    phases:
        The task phases, for the ground truth.
    """

    name: str
    seed: int
    description: str
    duration_s: float
    sampling_s: float
    grip_percent: float
    grip_schedule: tuple[tuple[float, float], ...] = ()
    release_s: float | None = None
    moves: tuple[Move, ...] = ()
    vibration: Vibration = Vibration()
    drop: WeightDrop | None = None
    start_height_m: float = 0.0
    grasp_offset_mm: tuple[float, float] = (0.0, 0.0)
    lighting: IlluminationConfig = field(default_factory=IlluminationConfig)
    marker_shape: str = "square"
    marker_size_mm: float = 12.0
    phases: tuple[Phase, ...] = ()
    scene: SceneParams = field(default_factory=SceneParams)
    gripper: GripperParams = field(default_factory=GripperParams)
    ft: FTParams = field(default_factory=FTParams)

    def __post_init__(self) -> None:
        if not (self.duration_s > 0 and 0 <= self.sampling_s <= self.duration_s):
            raise ConfigError(f"scenario {self.name!r}: need 0 <= sampling_s <= duration_s")
        check_percent(self.grip_percent)
        for t_s, pct in self.grip_schedule:
            check_percent(pct)
            if t_s < self.sampling_s:
                raise ConfigError(f"scenario {self.name!r}: grip command at {t_s} s falls in the "
                                  f"sampling stage")
        for move in self.moves:
            if move.start_s < self.sampling_s:
                raise ConfigError(f"scenario {self.name!r}: a move starts at {move.start_s} s, "
                                  f"inside the quiet sampling stage (0-{self.sampling_s} s)")
        ordered = sorted(self.moves, key=lambda m: m.start_s)
        for a, b in zip(ordered, ordered[1:], strict=False):
            if b.start_s < a.end_s - 1e-9:
                raise ConfigError(f"scenario {self.name!r}: moves overlap at {b.start_s} s")
        # Vibration and the moving LED may run during sampling (the paper samples the static
        # condition's uncertainty); robot actions and the weight may not.
        if self.drop is not None and self.drop.time_s < self.sampling_s:
            raise ConfigError(f"scenario {self.name!r}: weight dropped during sampling")

    def arm_offset(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Commanded gripper-base offset from its start (m) and velocity (m/s), no vibration."""
        pos = np.zeros(3)
        vel = np.zeros(3)
        for move in self.moves:
            if t_s <= move.start_s:
                continue
            dist, speed = move.progress(t_s)
            d = move.distance_m
            if d > 0:
                u = np.asarray(move.delta_m, dtype=float) / d
                pos += u * dist
                vel += u * speed
        return pos, vel

    def phase_at(self, t_s: float) -> int:
        """Index into :attr:`phases` of the phase at ``t_s`` (-1 outside all of them)."""
        for i, ph in enumerate(self.phases):
            if ph.start_s <= t_s < ph.end_s:
                return i
        return -1

    def to_dict(self) -> dict:
        """A JSON-friendly description (written into ``truth.json``)."""
        from dataclasses import asdict

        return asdict(self)


def _phases(*items: tuple[str, float], end_s: float) -> tuple[Phase, ...]:
    out = []
    for (name, start), nxt in zip(items, [*items[1:], ("", end_s)], strict=True):
        out.append(Phase(name, float(start), float(nxt[1])))
    return tuple(out)


def _offset(rng: np.random.Generator) -> tuple[float, float]:
    # The box is never grasped exactly centred on the camera axis.
    return (float(rng.uniform(-2.0, 2.0)), float(rng.uniform(-2.0, 2.0)))


def arm_settling_s(scene: SceneParams | None = None) -> float:
    """2 % settling time of the compliant arm after a move: ``4 / (zeta omega_n) = 8 m / kv``.

    The gripper base (arm, fingers and the held box: ``m``) on its servo spring-damper (``kv``)
    rings at its end-effector mode with an envelope ``exp(-kv t / 2 m)``; four time constants
    bring it to 2 % of its amplitude, the textbook settling time. With the defaults (1.3 kg,
    12 N s/m): 0.87 s. The load test judges detections once the arm is "stationed" (paper
    Sec. V-A), i.e. this long after the lift ends.
    """
    scene = SceneParams() if scene is None else scene
    mass = scene.arm_mass_kg + 2 * scene.finger_mass_kg + scene.box_mass_kg
    if scene.arm_damping_ns_m <= 0:
        return math.inf
    return 8.0 * mass / scene.arm_damping_ns_m


def _noise_start(sampling_s: float, noise_in_sampling: bool) -> float:
    """When vibration and the moving LED start: at 0 (captured by sampling) or after it."""
    return 0.0 if noise_in_sampling else sampling_s


def noise(seed: int = 0, *, duration_s: float = 6.0, sampling_s: float = 1.0,
          vibration_rms_m: float = 2e-4, led: bool = True, flicker: bool = False,
          grip_percent: float = PAPER_HOLD_PERCENT, marker_shape: str = "square",
          noise_in_sampling: bool = True) -> Scenario:
    """Static grasp (5 N per contact, lifted 50 cm) under a moving LED and arm vibration.

    Paper Sec. V-B "Illumination test procedure": after the pre-experiment procedure the
    other arm's LED moves up, down, right and left, back and forth, 25 cm away. No slip is
    expected: every slip the detector reports here is false. The vibration and the LED run
    during sampling too (``noise_in_sampling``, see the module docstring).
    """
    rng = np.random.default_rng(seed)
    t0 = sampling_s
    n0 = _noise_start(sampling_s, noise_in_sampling)
    return Scenario(
        name="noise", seed=seed, description=noise.__doc__.splitlines()[0],
        duration_s=duration_s, sampling_s=sampling_s, grip_percent=grip_percent,
        vibration=Vibration(rms_m=vibration_rms_m, start_s=n0),
        start_height_m=0.5, grasp_offset_mm=_offset(rng),
        lighting=lighting(led, led_start_s=n0 + float(rng.uniform(0.0, 0.3)),
                          led_period_s=float(rng.uniform(3.0, 5.0)), flicker=flicker),
        marker_shape=marker_shape,
        phases=_phases(("sampling", 0.0), ("illumination", t0), end_s=duration_s),
    )


def load(seed: int = 0, *, duration_s: float = 6.0, sampling_s: float = 1.0,
         weight_kg: float = 0.2, height_range_m: tuple[float, float] = (0.04, 0.08),
         lift_m: float = 0.5, lift_speed_m_s: float = 0.3,
         grip_percent: float = PAPER_HOLD_PERCENT, led: bool = False,
         vibration_rms_m: float = 0.0, marker_shape: str = "square",
         noise_in_sampling: bool = True, settled_drop: bool = True) -> Scenario:
    """Grasp at 5 N per contact, lift 50 cm at constant speed, hold, drop 200 g from 4-8 cm.

    Paper Sec. V-A: "The gripper was commanded to hold the box object with a static force of
    5N at each contact point ... lifts the grasped object straight up (50 cm) at a constant
    speed and stationed ... drop the load (200 gm) from a height ranging between 4cm to 8cm".
    The weight is dropped 0.3-0.7 s after the arm has settled (:func:`arm_settling_s` after the
    lift ends: "stationed", then the experimenter positions his hand); ``settled_drop=False``
    drops it 0.6-1.0 s after the lift ends (before issue 14).
    """
    rng = np.random.default_rng(seed)
    lift = Move(sampling_s + 0.2, (0.0, 0.0, lift_m), lift_speed_m_s, 1.5)
    hold_s = lift.end_s
    scene = replace(SceneParams(), weight_mass_kg=weight_kg)
    if settled_drop:
        drop_s = hold_s + arm_settling_s(scene) + float(rng.uniform(0.3, 0.7))
    else:
        drop_s = hold_s + float(rng.uniform(0.6, 1.0))
    height = float(rng.uniform(*height_range_m))
    offset = _offset(rng)
    if drop_s + 0.5 > duration_s:
        raise ConfigError(f"load: duration_s={duration_s} leaves no time after the drop at "
                          f"{drop_s:.2f} s")
    # "stationed": the arm has settled after the lift; the load test is judged from here on.
    settled_s = hold_s + arm_settling_s(scene)
    stationed = (("stationed", settled_s),) if settled_s < drop_s else ()
    n0 = _noise_start(sampling_s, noise_in_sampling)
    light = lighting(led, led_start_s=n0 + float(rng.uniform(0.0, 0.3)),
                     led_period_s=float(rng.uniform(3.0, 5.0)))
    return Scenario(
        name="load", seed=seed, description=load.__doc__.splitlines()[0],
        duration_s=duration_s, sampling_s=sampling_s, grip_percent=grip_percent,
        moves=(lift,), drop=WeightDrop(drop_s, height),
        vibration=Vibration(rms_m=vibration_rms_m, start_s=n0),
        grasp_offset_mm=offset, lighting=light, marker_shape=marker_shape,
        scene=scene,
        phases=_phases(("sampling", 0.0), ("grasp", sampling_s), ("lift", lift.start_s),
                       ("hold", hold_s), *stationed, ("load", drop_s), end_s=duration_s),
    )


def load_noise(seed: int = 0, **params) -> Scenario:
    """``load`` under the moving LED and arm vibration (Sec. V-B, "actual slips under uncertainty")."""
    params.setdefault("led", True)
    params.setdefault("vibration_rms_m", 2e-4)
    return replace(load(seed, **params), name="load-noise",
                   description=load_noise.__doc__.splitlines()[0])


def lift_slip(seed: int = 0, *, duration_s: float = 4.0, sampling_s: float = 1.0,
              grip_percent: float = 3.0, lift_m: float = 0.1, lift_speed_m_s: float = 0.2,
              marker_shape: str = "square") -> Scenario:
    """Lift with too little grip (3 % = 1.2 N per contact < m g / 2 mu): the box slips.

    Open loop the fingers slide up along the box, which stays on the table; closed loop the
    controller has to raise the grip before the marker leaves the view.
    """
    rng = np.random.default_rng(seed)
    lift = Move(sampling_s + float(rng.uniform(0.1, 0.4)), (0.0, 0.0, lift_m), lift_speed_m_s, 2.0)
    return Scenario(
        name="lift-slip", seed=seed, description=lift_slip.__doc__.splitlines()[0],
        duration_s=duration_s, sampling_s=sampling_s, grip_percent=grip_percent,
        moves=(lift,), grasp_offset_mm=_offset(rng), marker_shape=marker_shape,
        phases=_phases(("sampling", 0.0), ("grasp", sampling_s), ("lift", lift.start_s),
                       ("hold", lift.end_s), end_s=duration_s),
    )


def manipulation(seed: int = 0, *, duration_s: float = 10.0, sampling_s: float = 1.0,
                 led: bool = False, vibration_rms_m: float = 1e-4, weight_kg: float = 0.2,
                 drop_height_m: float | None = None,
                 paper_grips: tuple[float, float, float] = (43.0, 63.0, 72.0),
                 marker_shape: str = "square", noise_in_sampling: bool = True,
                 lower_overtravel_m: float = 0.0) -> Scenario:
    """The complete task of Sec. VI-B (Fig. 11; Fig. 12 with ``led=True``).

    Caging (2 %), a 5 cm lift that slips under caging, lift to 50 cm, a fast 0.45 m move at
    1 m/s, loading (200 g dropped from 4-8 cm), lowering to surface contact, release, retreat.
    Lowering brings the gripper base back to the height it grasped the box at, where the box
    rests on the table ("lowering and surface contact", Fig. 11): the table takes the weight
    from the fingers. ``lower_overtravel_m`` lowers further (0.02: this project's protocol
    before issue 14, when the table pushed the box up between the fingers). The scripted grip
    commands are the paper's controller outputs: 43 % after the caging slip, 63 % during the
    fast move, 72 % after the load (``paper_grips``).
    """
    if not (math.isfinite(lower_overtravel_m) and 0.0 <= lower_overtravel_m <= 0.05):
        raise ConfigError(f"lower_overtravel_m must be within 0-0.05 m, got {lower_overtravel_m!r}")
    rng = np.random.default_rng(seed)
    t0 = sampling_s
    cage_lift = Move(t0 + 0.2, (0.0, 0.0, 0.05), 0.2, 2.0)
    lift = Move(cage_lift.end_s + 0.5, (0.0, 0.0, 0.45), 0.5, 2.0)
    fast = Move(lift.end_s + 0.4, (0.45, 0.0, 0.0), 1.0, 4.0)
    drop_s = fast.end_s + float(rng.uniform(0.5, 0.8))
    height = drop_height_m if drop_height_m is not None else float(rng.uniform(0.04, 0.08))
    lower = Move(drop_s + 1.0, (0.0, 0.0, -(cage_lift.delta_m[2] + lift.delta_m[2]
                                           + lower_overtravel_m)), 0.5, 2.0)
    release_s = lower.end_s + 0.4
    retreat = Move(release_s + 0.4, (0.0, 0.0, 0.1), 0.3, 2.0)
    if retreat.end_s > duration_s:
        raise ConfigError(f"manipulation needs duration_s >= {retreat.end_s:.2f} s")
    g1, g2, g3 = paper_grips
    # The scripted commands come a few 500 us windows after each disturbance starts, as the
    # paper's online controller's would: the caging slip starts ~20 ms into the lift (the arm
    # is compliant), the weight lands sqrt(2 h / g) after the release.
    impact_s = drop_s + math.sqrt(2 * height / 9.81)
    schedule = ((cage_lift.start_s + 0.03, g1), (fast.start_s + 0.1, g2), (impact_s + 0.005, g3))
    return Scenario(
        name="manipulation", seed=seed, description=manipulation.__doc__.splitlines()[0],
        duration_s=duration_s, sampling_s=sampling_s, grip_percent=CAGING_PERCENT,
        grip_schedule=schedule, release_s=release_s,
        moves=(cage_lift, lift, fast, lower, retreat),
        vibration=Vibration(rms_m=vibration_rms_m, start_s=_noise_start(t0, noise_in_sampling)),
        drop=WeightDrop(drop_s, height), grasp_offset_mm=_offset(rng),
        lighting=lighting(led, led_start_s=_noise_start(t0, noise_in_sampling) + 0.1,
                          led_period_s=float(rng.uniform(3, 5))),
        marker_shape=marker_shape, scene=replace(SceneParams(), weight_mass_kg=weight_kg),
        phases=_phases(("sampling", 0.0), ("caging", t0), ("caging-lift", cage_lift.start_s),
                       ("lift", lift.start_s), ("move", fast.start_s), ("load", drop_s),
                       ("lower", lower.start_s), ("release", release_s), end_s=duration_s),
    )


#: Scenario builders by name: ``SCENARIOS[name](seed=..., **params) -> Scenario``.
SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "noise": noise,
    "load": load,
    "load-noise": load_noise,
    "lift-slip": lift_slip,
    "manipulation": manipulation,
}


def make_scenario(name: str, seed: int = 0, **params) -> Scenario:
    """Build the named scenario; unknown names and parameters raise :class:`ConfigError`.

    >>> make_scenario("load", seed=1).phases[0].name
    'sampling'
    """
    try:
        builder = SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"unknown scenario {name!r}; choose one of "
                          f"{', '.join(sorted(SCENARIOS))}") from None
    try:
        return builder(seed, **params)
    except TypeError as exc:
        raise ConfigError(f"scenario {name!r}: {exc}") from None


def vibration_offsets(vib: Vibration, seed: int):
    """A function ``t_s -> (pos_m (3,), vel_m_s (3,))`` for the seeded vibration ``vib``."""
    if vib.rms_m <= 0:
        zero = np.zeros(3)
        return lambda t_s: (zero, zero)
    rng = np.random.default_rng([seed, 0x5EED])
    lo, hi = vib.band_hz
    freqs = np.exp(rng.uniform(np.log(lo), np.log(hi), size=(3, vib.components)))
    phases = rng.uniform(0, 2 * np.pi, size=(3, vib.components))
    # Equal-amplitude components: rms of the sum = amp * sqrt(n / 2).
    amp = vib.rms_m / math.sqrt(vib.components / 2)
    omega = 2 * np.pi * freqs

    def offsets(t_s: float) -> tuple[np.ndarray, np.ndarray]:
        if t_s < vib.start_s:
            zero = np.zeros(3)
            return zero, zero
        # Fade in over 0.2 s so the sampling stage's end is not a jolt.
        tau = t_s - vib.start_s
        env = min(1.0, tau / 0.2)
        denv = 1.0 / 0.2 if tau < 0.2 else 0.0
        arg = omega * tau + phases
        s = np.sin(arg).sum(axis=1) * amp
        c = (omega * np.cos(arg)).sum(axis=1) * amp
        return env * s, env * c + denv * s

    return offsets
