"""The MuJoCo grasp scene, generated in code as an MJCF string.

World frame: z up, the table top at z = 0. The gripper closes along world y: the *camera
finger* (transparent plate, DAVIS 240C behind it) is on the -y side, the *F/T finger* (plate on
an ATI Nano17) on the +y side. The box stands on the table between them with its marker face
(the -y face) towards the camera.

Model choices (and why):

- Coulomb friction with elliptic cones (``cone="elliptic"``), the paper's friction cone
  (Eq. 1, ``sqrt(f_o^2 + f_t^2) <= mu f_n``). ``impratio`` makes the friction constraint much
  stiffer than the normal one, and the *noslip* pass (``noslip_iterations``, solved down to
  ``noslip_tolerance``) makes a sticking contact rigid in shear: the box holds exactly when
  ``2 mu F_n >= m g`` (tested within 2 %) and does not creep (< 0.05 um/s at a 3x margin).
- Contacts are explicit ``<pair>`` elements (every geom has ``contype = conaffinity = 0``), so
  each pair has exactly the friction stated here instead of MuJoCo's max-of-both rule. Pairs
  do **not** inherit ``<default><geom>`` settings, so every pair states its own ``solref``,
  ``solreffriction``, ``solimp``, ``margin`` and ``gap`` (:func:`pair_solver_params`).
- Contact compliance: MuJoCo's soft contact is a spring-damper in the normal direction
  (``solref`` time constant and damping ratio, ``solimp`` impedance); per contact point its
  stiffness is ``K = imp^2 / ((1 - imp) dmax^2 tc^2 zeta^2 A)`` (``A`` the constraint-space
  inverse inertia). With the defaults one 5 cm face (4 contact points) is 1.5e6 N/m: 3.3 um
  of penetration at 5 N, the order of a real flat acrylic-on-plastic contact. Friction has no
  position term (``aref = -b v``, ``b = 2 / (dmax tc)``), so once the noslip pass has made
  the tangential acceleration equal to ``aref``, a sticking contact keeps no elastic
  tangential offset: the real contact's few um of reversible micro-slip are not modelled.
- Integrator: semi-implicit ``Euler`` with explicit damping (``eulerdamp`` off). MuJoCo sizes
  the constraint forces against the plain mass matrix and applies implicit damping afterwards
  (``implicitfast`` for the servo's ``kv``, ``Euler`` + ``eulerdamp`` for joint damping), so
  implicit damping of the arm makes the fingers accelerate less than the contact solve
  assumed: with ``implicitfast`` the grasped box slid along the fingers in proportion to
  ``kv`` while the arm accelerated (2.5, 17.5, 33.6 um during the 50 cm lift of ``load`` at
  ``kv`` = 0, 12, 24 N s/m, measured with MuJoCo's default pair solref). Explicit damping is
  stable here by a wide margin (``dt c / m`` = 0.005 for the arm, 0.02 for a finger;
  :class:`SceneParams` refuses more than 0.5).
- The two fingers sit on slide joints coupled by a joint equality (a parallel jaw: one motor,
  symmetric fingers); each is pushed inwards by a motor whose force is the gripper's *actual*
  grip force (:mod:`evslip.sim.gripper` models the command-to-force lag).
- The arm is not modelled joint by joint: the gripper base rides on three slide joints driven by
  position servos (``kp`` stiffness, ``kv`` damping) towards a commanded trajectory, i.e. a
  spring-damper between the commanded and the actual pose, so a compliant arm (Baxter's series
  elastic actuators) lags and vibrates. The arm's own weight is gravity-compensated
  (``gravcomp``) as Baxter's controller does; the object's weight is not.
- The weight block hangs on a weld to a mocap body (the experimenter's hand) placed above the
  box; turning the weld off drops it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evslip.errors import ConfigError, MissingDependencyError

#: Density of the steel weight blocks (kg/m^3): fixes their size from their mass.
STEEL_DENSITY_KG_M3 = 7850.0


@dataclass(frozen=True)
class SceneParams:
    """Geometry, masses, friction and compliance of the grasp scene (SI units).

    Parameters
    ----------
    box_size_m:
        Edge of the cubic test object (the paper's "square box"; its size is not given, 5 cm fits
        the DAVIS view through the finger).
    box_mass_kg:
        Mass of the box (not given in the paper). 0.2 kg: with ``mu = 0.7`` the paper's static
        holding force of 5 N per contact (Sec. V-A) carries 0.71 kg, so the box holds with a 3.6x
        margin, the 80 g / 200 g weights still hold statically, and their impact from 4-8 cm
        makes the box slip (2.0-3.3 mm for 80 g, 12-21 mm for 200 g at 5 N; 0.2-0.35 mm and
        1.1-1.9 mm at 24 N; measured, docs/sim.md).
    friction_mu:
        Coulomb coefficient between the acrylic plates and the box (acrylic on wood or printed
        plastic is roughly 0.4-0.8; an assumption, the paper only says "empirically
        determined").
    table_mu:
        Box/table friction.
    plate_half_m:
        Half extents (x, thickness y, z) of each finger plate.
    finger_mass_kg, arm_mass_kg:
        Moving masses of one finger and of the gripper base (the arm's effective end mass).
    arm_stiffness_n_m, arm_damping_ns_m:
        Spring-damper between the commanded and the actual gripper base position, per axis.
        2000 N/m on 1.1 kg gives a 6.8 Hz end-effector mode, damping ratio 0.13: a soft,
        series-elastic arm (Baxter's published joint stiffness is low; these are assumptions).
    finger_damping_ns_m:
        Viscous damping of each finger slide (motor and gear friction).
    weight_mass_kg:
        The dropped weight (paper: 0.08 kg and 0.2 kg, Sec. IV).
    timestep_s:
        Physics step; at most 0.5 ms (issue 6).
    impratio:
        Ratio of the friction to the normal constraint impedance (elliptic cones): 20 makes the
        main solver's friction nearly hard, so the noslip pass starts close to its answer
        (held at a 3x margin the box creeps 1e-4 um/s; 2e-3 um/s with 1, measured).
    noslip_iterations, noslip_tolerance:
        The noslip pass re-solves the friction forces without regularisation, which removes
        MuJoCo's soft-contact creep. It stops at ``noslip_tolerance`` (relative residual):
        MuJoCo's default 1e-6 stops it after a couple of iterations and leaves 0.13 um/s of
        creep at a 3x friction margin (1.8 um/s with MuJoCo's default pair solref); 1e-10
        leaves 1e-4 um/s (measured, docs/sim.md). It converges in about 5 iterations; 20 is
        the cap.
    contact_timeconst_s, contact_dampratio:
        ``solref`` of every contact pair (normal and friction, ``solreffriction``): the time
        constant and damping ratio of the constraint's reference mass-spring-damper. 2 ms is
        the stiffest MuJoCo keeps stable at the 0.5 ms step (it needs ``tc >= 2 dt``; 4 steps
        leaves a margin) and gives a 5 cm face 1.5e6 N/m: 3.3 um of penetration at 5 N, as
        for a real flat acrylic/plastic contact (a few um), instead of MuJoCo's default
        (20 ms: 0.5 mm at 5 N, 2.5 mm at 40 N). Damping ratio 1 (critical): the contact
        spring itself does not ring (contacts of acrylic, plastic and steel are lossy).
        Friction's reference ``aref = -b v``, ``b = 2 / (dmax tc)``, damps any tangential
        velocity of a sticking contact within ``1 / b`` = 1 ms.
    contact_dmin, contact_dmax, contact_width_m:
        ``solimp`` of every pair: the impedance (the fraction of the reference acceleration
        the contact achieves) rises from ``dmin`` at touch to ``dmax`` at ``width`` of
        penetration (midpoint 0.5, power 2). 0.95 sets the stiffness above (a 5-40 N grip
        penetrates 3-27 um, where the impedance stays at 0.95: a linear spring); 0.99 at
        0.5 mm stiffens the contact 5x for hard impacts (a steel weight landing on the box).
    """

    box_size_m: float = 0.05
    box_mass_kg: float = 0.2
    friction_mu: float = 0.7
    table_mu: float = 0.6
    plate_half_m: tuple[float, float, float] = (0.035, 0.004, 0.04)
    finger_mass_kg: float = 0.05
    arm_mass_kg: float = 1.0
    arm_stiffness_n_m: float = 2000.0
    arm_damping_ns_m: float = 12.0
    finger_damping_ns_m: float = 2.0
    weight_mass_kg: float = 0.2
    timestep_s: float = 0.0005
    impratio: float = 20.0
    noslip_iterations: int = 20
    noslip_tolerance: float = 1e-10
    contact_timeconst_s: float = 0.002
    contact_dampratio: float = 1.0
    contact_dmin: float = 0.95
    contact_dmax: float = 0.99
    contact_width_m: float = 0.0005

    def __post_init__(self) -> None:
        positive = ("box_size_m", "box_mass_kg", "friction_mu", "table_mu", "finger_mass_kg",
                    "arm_mass_kg", "arm_stiffness_n_m", "weight_mass_kg", "timestep_s",
                    "impratio", "noslip_tolerance", "contact_timeconst_s",
                    "contact_dampratio", "contact_width_m")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise ConfigError(f"SceneParams.{name} must be a positive number, got {value!r}")
        if self.timestep_s > 0.0005 + 1e-12:
            raise ConfigError(f"SceneParams.timestep_s={self.timestep_s} exceeds 0.5 ms")
        if any(h <= 0 for h in self.plate_half_m) or len(self.plate_half_m) != 3:
            raise ConfigError(f"SceneParams.plate_half_m must be 3 positive numbers, "
                              f"got {self.plate_half_m!r}")
        if self.arm_damping_ns_m < 0 or self.finger_damping_ns_m < 0:
            raise ConfigError("damping must be >= 0")
        if not (isinstance(self.noslip_iterations, int) and self.noslip_iterations >= 1):
            raise ConfigError(f"SceneParams.noslip_iterations must be an int >= 1 (the noslip "
                              f"pass holds static friction), got {self.noslip_iterations!r}")
        if not (0 < self.contact_dmin <= self.contact_dmax < 1):
            raise ConfigError(f"SceneParams needs 0 < contact_dmin <= contact_dmax < 1, got "
                              f"{self.contact_dmin!r}, {self.contact_dmax!r}")
        # MuJoCo silently raises a time constant below 2 steps to 2 steps ("refsafe"): refuse
        # it instead, so the parameter always means what it says.
        if self.contact_timeconst_s < 2 * self.timestep_s - 1e-12:
            raise ConfigError(f"SceneParams.contact_timeconst_s={self.contact_timeconst_s} is "
                              f"below 2 timesteps ({2 * self.timestep_s} s)")
        # Damping is integrated explicitly (see the module docstring): keep it far from the
        # explicit stability limit dt c / m < 2.
        for name, c, mass in (("arm_damping_ns_m", self.arm_damping_ns_m,
                               self.arm_mass_kg + 2 * self.finger_mass_kg),
                              ("finger_damping_ns_m", self.finger_damping_ns_m,
                               self.finger_mass_kg)):
            ratio = self.timestep_s * c / mass
            if ratio > 0.5:
                raise ConfigError(f"SceneParams.{name}={c} is too stiff for explicit damping at "
                                  f"this timestep (dt c / m = {ratio:.2f} > 0.5)")

    @property
    def weight_size_m(self) -> float:
        """Edge of the steel weight cube."""
        return (self.weight_mass_kg / STEEL_DENSITY_KG_M3) ** (1.0 / 3.0)

    @property
    def grasp_height_m(self) -> float:
        """Height of the box centre (and of the finger centres) when the box stands on the table."""
        return self.box_size_m / 2


def _f(x: float) -> str:
    return repr(float(x))


#: Friction of the pairs that only matter in passing (the weight landing on the box or the
#: table, a plate scraping the table while lowering): rough assumptions (steel or acrylic on
#: wood/PLA), not calibrated.
AUX_FRICTION_MU = {("weight", "box"): 0.3, ("weight", "table"): 0.3,
                   ("weight", "plate_cam"): 0.2, ("weight", "plate_ft"): 0.2,
                   ("plate_cam", "table"): 0.3, ("plate_ft", "table"): 0.3}


def contact_pairs(params: SceneParams = SceneParams()) -> dict[tuple[str, str], float]:
    """Every contact pair of the scene, ``(geom1, geom2) -> mu`` (sliding friction)."""
    return {("box", "plate_cam"): params.friction_mu, ("box", "plate_ft"): params.friction_mu,
            ("box", "table"): params.table_mu, **AUX_FRICTION_MU}


def pair_solver_params(params: SceneParams = SceneParams()) -> dict[str, tuple[float, ...]]:
    """The solver attributes every ``<pair>`` states (pairs inherit no ``<default><geom>``).

    ``margin = gap = 0``: a contact acts only while the bodies overlap, as a rigid plate
    pushes nothing before it touches.
    """
    p = params
    solref = (p.contact_timeconst_s, p.contact_dampratio)
    return {"solref": solref, "solreffriction": solref,
            "solimp": (p.contact_dmin, p.contact_dmax, p.contact_width_m, 0.5, 2.0),
            "margin": (0.0,), "gap": (0.0,)}


def _pair_xml(geom1: str, geom2: str, mu: float, solver: dict[str, tuple[float, ...]]) -> str:
    attrs = " ".join(f'{k}="{" ".join(_f(v) for v in vals)}"' for k, vals in solver.items())
    return (f'<pair geom1="{geom1}" geom2="{geom2}" condim="3" friction="{_f(mu)} {_f(mu)}" '
            f'{attrs}/>')


def scene_xml(params: SceneParams = SceneParams()) -> str:
    """The MJCF text of the scene (fingers touching the box, box on the table, weight parked).

    Examples
    --------
    >>> "cone=\\"elliptic\\"" in scene_xml()
    True
    """
    p = params
    a = p.box_size_m / 2
    hx, ht, hz = p.plate_half_m
    finger_y = a + ht  # finger body centre: plate inner face touching the box face
    w = p.weight_size_m / 2
    solver = pair_solver_params(p)
    pairs = "\n    ".join(_pair_xml(g1, g2, mu, solver)
                           for (g1, g2), mu in contact_pairs(p).items())
    kp = p.arm_stiffness_n_m
    kv = p.arm_damping_ns_m
    hand_z = p.box_size_m + 0.06 + w
    # Plates taller than the box: lift their centre so they clear the table by 5 mm.
    plate_dz = max(0.0, hz - a + 0.005)
    return f"""<mujoco model="evslip_grasp">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(p.timestep_s)}" gravity="0 0 -9.81" cone="elliptic"
          impratio="{_f(p.impratio)}" noslip_iterations="{int(p.noslip_iterations)}"
          noslip_tolerance="{_f(p.noslip_tolerance)}" integrator="Euler">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <geom name="table" type="box" size="0.6 0.6 0.02" pos="0 0 -0.02"/>
    <body name="arm" pos="0 0 {_f(p.grasp_height_m)}" gravcomp="1">
      <joint name="arm_x" type="slide" axis="1 0 0"/>
      <joint name="arm_y" type="slide" axis="0 1 0"/>
      <joint name="arm_z" type="slide" axis="0 0 1"/>
      <geom name="palm" type="box" size="0.04 {_f(finger_y + 0.02)} 0.01"
            pos="0 0 {_f(plate_dz + hz + 0.02)}" mass="{_f(p.arm_mass_kg)}"/>
      <body name="finger_cam" pos="0 {_f(-finger_y)} 0" gravcomp="1">
        <joint name="grip_cam" type="slide" axis="0 1 0" range="-0.03 0.02"
               damping="{_f(p.finger_damping_ns_m)}"/>
        <geom name="plate_cam" type="box" size="{_f(hx)} {_f(ht)} {_f(hz)}" pos="0 0 {_f(plate_dz)}"
              mass="{_f(p.finger_mass_kg)}"/>
        <site name="plate_cam" pos="0 {_f(ht)} 0"/>
      </body>
      <body name="finger_ft" pos="0 {_f(finger_y)} 0" gravcomp="1">
        <joint name="grip_ft" type="slide" axis="0 -1 0" range="-0.03 0.02"
               damping="{_f(p.finger_damping_ns_m)}"/>
        <geom name="plate_ft" type="box" size="{_f(hx)} {_f(ht)} {_f(hz)}" pos="0 0 {_f(plate_dz)}"
              mass="{_f(p.finger_mass_kg)}"/>
        <site name="ft" pos="0 {_f(-ht)} 0"/>
      </body>
    </body>
    <body name="box" pos="0 0 {_f(a)}">
      <freejoint name="box"/>
      <geom name="box" type="box" size="{_f(a)} {_f(a)} {_f(a)}" mass="{_f(p.box_mass_kg)}"/>
      <site name="marker" pos="0 {_f(-a)} 0"/>
    </body>
    <body name="weight" pos="0 0 {_f(hand_z)}">
      <freejoint name="weight"/>
      <geom name="weight" type="box" size="{_f(w)} {_f(w)} {_f(w)}"
            mass="{_f(p.weight_mass_kg)}"/>
    </body>
    <body name="hand" mocap="true" pos="0 0 {_f(hand_z)}"/>
  </worldbody>
  <contact>
    {pairs}
  </contact>
  <equality>
    <joint name="jaw_coupling" joint1="grip_cam" joint2="grip_ft" polycoef="0 1 0 0 0"/>
    <weld name="hand_weight" body1="hand" body2="weight"/>
  </equality>
  <sensor>
    <contact name="contact_ft" geom1="plate_ft" data="found force torque pos" reduce="netforce"/>
    <contact name="contact_cam" geom1="plate_cam" data="found force torque pos"
             reduce="netforce"/>
  </sensor>
  <actuator>
    <motor name="grip_cam" joint="grip_cam"/>
    <motor name="grip_ft" joint="grip_ft"/>
    <position name="arm_x" joint="arm_x" kp="{_f(kp)}" kv="{_f(kv)}"/>
    <position name="arm_y" joint="arm_y" kp="{_f(kp)}" kv="{_f(kv)}"/>
    <position name="arm_z" joint="arm_z" kp="{_f(kp)}" kv="{_f(kv)}"/>
  </actuator>
</mujoco>
"""


def import_mujoco():
    """Import :mod:`mujoco`, or raise :class:`MissingDependencyError` naming the extra."""
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise MissingDependencyError("the grasp simulator", "sim", "mujoco") from exc
    return mujoco


class Scene:
    """A compiled scene: ``model`` (fixed) and ``data`` (state), plus named indices.

    Parameters
    ----------
    params:
        The scene description.
    """

    def __init__(self, params: SceneParams = SceneParams()) -> None:
        mujoco = import_mujoco()
        self.params = params
        self.mujoco = mujoco
        try:
            self.model = mujoco.MjModel.from_xml_string(scene_xml(params))
        except ValueError as exc:
            raise ConfigError(f"the generated MJCF scene does not compile: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        m = self.model
        obj = mujoco.mjtObj

        def jid(name: str) -> int:
            return mujoco.mj_name2id(m, obj.mjOBJ_JOINT, name)

        def bid(name: str) -> int:
            return mujoco.mj_name2id(m, obj.mjOBJ_BODY, name)

        def gid(name: str) -> int:
            return mujoco.mj_name2id(m, obj.mjOBJ_GEOM, name)

        def sid(name: str) -> int:
            return mujoco.mj_name2id(m, obj.mjOBJ_SITE, name)

        self.body_box = bid("box")
        self.body_weight = bid("weight")
        self.body_arm = bid("arm")
        self.body_finger_cam = bid("finger_cam")
        self.body_finger_ft = bid("finger_ft")
        self.geom_box = gid("box")
        self.geom_plate_cam = gid("plate_cam")
        self.geom_plate_ft = gid("plate_ft")
        self.geom_weight = gid("weight")
        self.geom_table = gid("table")
        self.site_plate_cam = sid("plate_cam")
        self.site_ft = sid("ft")
        self.site_marker = sid("marker")
        self.mocap_hand = int(m.body_mocapid[bid("hand")])
        self.eq_weight = mujoco.mj_name2id(m, obj.mjOBJ_EQUALITY, "hand_weight")
        self.qadr_box = int(m.jnt_qposadr[jid("box")])
        self.vadr_box = int(m.jnt_dofadr[jid("box")])
        self.qadr_weight = int(m.jnt_qposadr[jid("weight")])
        self.vadr_weight = int(m.jnt_dofadr[jid("weight")])
        self.qadr_arm = [int(m.jnt_qposadr[jid(n)]) for n in ("arm_x", "arm_y", "arm_z")]
        self.act_grip = [mujoco.mj_name2id(m, obj.mjOBJ_ACTUATOR, n) for n in ("grip_cam", "grip_ft")]
        self.act_arm = [mujoco.mj_name2id(m, obj.mjOBJ_ACTUATOR, n) for n in ("arm_x", "arm_y", "arm_z")]
        self.qadr_grip = [int(m.jnt_qposadr[jid(n)]) for n in ("grip_cam", "grip_ft")]
        self._sensor_adr = {
            "ft": int(m.sensor_adr[mujoco.mj_name2id(m, obj.mjOBJ_SENSOR, "contact_ft")]),
            "cam": int(m.sensor_adr[mujoco.mj_name2id(m, obj.mjOBJ_SENSOR, "contact_cam")]),
        }
        self.vadr_arm = [int(m.jnt_dofadr[jid(n)]) for n in ("arm_x", "arm_y", "arm_z")]
        self.timestep_s = float(m.opt.timestep)
        self._arm_kv_over_kp = params.arm_damping_ns_m / params.arm_stiffness_n_m
        self._site_vel = np.zeros(6)
        mujoco.mj_forward(m, self.data)

    # -- inputs ---------------------------------------------------------------------------
    def set_grip_force(self, force_n: float) -> None:
        """Push both fingers inwards with ``force_n`` (the gripper's actual force)."""
        self.data.ctrl[self.act_grip] = force_n

    def set_arm_target(self, pos_m: np.ndarray, vel_m_s: np.ndarray) -> None:
        """Servo the gripper base towards ``pos_m`` (offset from its start) moving at ``vel_m_s``.

        MuJoCo's position servo damps the absolute velocity (``-kv qdot``); adding ``kv/kp *
        vel`` to the set point turns it into a spring-damper on the *tracking error*, i.e.
        ``kp (x_cmd - x) + kv (v_cmd - v)``.
        """
        self.data.ctrl[self.act_arm] = np.asarray(pos_m) + self._arm_kv_over_kp * np.asarray(vel_m_s)

    def hold_weight_at(self, pos_m: np.ndarray) -> None:
        """Place the experimenter's hand (holding the weight) at ``pos_m`` (world)."""
        self.data.mocap_pos[self.mocap_hand] = pos_m

    def release_weight(self) -> None:
        """Open the hand: the weight falls."""
        self.data.eq_active[self.eq_weight] = 0

    @property
    def weight_released(self) -> bool:
        return not bool(self.data.eq_active[self.eq_weight])

    def step(self) -> None:
        """A plain ``mj_step`` (used while settling)."""
        self.mujoco.mj_step(self.model, self.data)

    def observe_step(self) -> None:
        """Finish the current step and compute the kinematics of the new state.

        ``mj_step2`` (dynamics, constraints, integration from t to t + dt) then ``mj_step1``
        (positions and velocities at t + dt): poses and velocities read afterwards belong to
        the new time, contact forces to the last constraint solve (at most one step old).
        Call :meth:`begin` once before the first of these.
        """
        self.mujoco.mj_step2(self.model, self.data)
        self.mujoco.mj_step1(self.model, self.data)

    def begin(self) -> None:
        """Compute the kinematics of the current state (before the first :meth:`observe_step`)."""
        self.mujoco.mj_step1(self.model, self.data)

    # -- observations ---------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def marker_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Marker face centre and box x axis relative to the camera finger, in the finger frame.

        The finger frame is world-aligned (the arm and the fingers only translate). Returns
        ``(offset_m, box_x_axis)``: the marker centre minus the camera point (the plate's inner
        face on the camera axis), and the box's x axis, both in world coordinates.
        """
        d = self.data
        offset = d.site_xpos[self.site_marker] - d.site_xpos[self.site_plate_cam]
        return offset, d.xmat[self.body_box].reshape(3, 3)[:, 0]

    def slip_velocity(self) -> tuple[float, float, float]:
        """Tangential velocity of the marker centre relative to the camera finger (m/s, in world
        x and z) and the box's angular velocity about the camera axis (rad/s, world y)."""
        d = self.data
        self.mujoco.mj_objectVelocity(self.model, d, self.mujoco.mjtObj.mjOBJ_SITE,
                                      self.site_marker, self._site_vel, 0)
        finger_v = d.qvel[self.vadr_arm]  # fingers slide along y only, so x/z move with the arm
        return (float(self._site_vel[3] - finger_v[0]), float(self._site_vel[5] - finger_v[2]),
                float(self._site_vel[1]))

    def _net_contact(self, plate: str) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """(contacts found, force on the plate, torque on the plate about ``pos``, ``pos``)."""
        adr = self._sensor_adr[plate]
        sd = self.data.sensordata
        # The sensor reports what the plate (geom1) exerts on the other geoms, in a
        # world-aligned frame at the force-weighted contact centroid: negate for the plate.
        return (float(sd[adr]), -sd[adr + 1:adr + 4], -sd[adr + 4:adr + 7], sd[adr + 7:adr + 10])

    def normal_force(self, plate: str = "ft") -> float:
        """Total contact normal force on a finger plate (N): the net contact force along the
        plate's inward normal (the grip axis)."""
        found, force, _, _ = self._net_contact(plate)
        if found == 0:
            return 0.0
        return float(force[1] if plate == "ft" else -force[1])

    def plate_wrench(self, plate: str = "ft", *, about: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Total contact force and torque that other bodies exert *on* a finger plate (world).

        ``plate`` is ``"ft"`` or ``"cam"``; the torque is taken about ``about`` (default: the
        centre of the plate's contact face, on the finger's axis).
        """
        site = self.site_ft if plate == "ft" else self.site_plate_cam
        origin = self.data.site_xpos[site] if about is None else np.asarray(about)
        found, force, torque, pos = self._net_contact(plate)
        if found == 0:
            return np.zeros(3), np.zeros(3)
        r = pos - origin
        # np.cross is slow on 3-vectors; this runs at the F/T rate.
        moment = np.array([r[1] * force[2] - r[2] * force[1], r[2] * force[0] - r[0] * force[2],
                           r[0] * force[1] - r[1] * force[0]])
        return force.copy(), torque + moment
