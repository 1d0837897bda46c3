"""Contacts that stick: the compiled pair parameters, creep, the lift, the vibration response.

The regression figures (the grasped box crept 1.8 um/s at a 3x friction margin, moved 17 um
along the fingers during the 50 cm lift, 3.7 um peak-to-peak under the arm's vibration) came
from pairs that had MuJoCo's default solref/solimp and from implicit servo damping; see
docs/sim.md, "Contacts and creep".
"""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="the simulator needs the [sim] extra (mujoco)")

from evslip.sim.scenarios import make_scenario  # noqa: E402
from evslip.sim.scene import Scene, SceneParams  # noqa: E402
from evslip.sim.simulation import Simulation  # noqa: E402

G = 9.81


def _geom_name(model, gid: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(gid))


def _compiled_pairs(model) -> dict[frozenset, int]:
    # MuJoCo reorders the pairs (and may swap geom1/geom2): key them by the unordered names.
    names = [(_geom_name(model, model.pair_geom1[i]), _geom_name(model, model.pair_geom2[i]))
             for i in range(model.npair)]
    return {frozenset(pair): i for i, pair in enumerate(names)}


@pytest.mark.parametrize("params", [
    SceneParams(),
    SceneParams(contact_timeconst_s=0.004, friction_mu=0.5, table_mu=0.4),
])
def test_every_pair_carries_the_scene_parameters(params):
    model = Scene(params).model
    pairs = _compiled_pairs(model)
    for i in pairs.values():  # the one parameter both the old and the new scene have
        assert model.pair_solref[i] == pytest.approx([params.contact_timeconst_s, 1.0])
    from evslip.sim.scene import contact_pairs, pair_solver_params

    solver = pair_solver_params(params)
    expected = contact_pairs(params)
    assert set(pairs) == {frozenset(k) for k in expected}
    for (g1, g2), mu in expected.items():
        i = pairs[frozenset((g1, g2))]
        assert model.pair_dim[i] == 3
        assert model.pair_friction[i][:2] == pytest.approx([mu, mu])
        assert model.pair_solref[i] == pytest.approx(solver["solref"])
        assert model.pair_solreffriction[i] == pytest.approx(solver["solreffriction"])
        assert model.pair_solimp[i] == pytest.approx(solver["solimp"])
        assert model.pair_margin[i] == pytest.approx(solver["margin"][0])
        assert model.pair_gap[i] == pytest.approx(solver["gap"][0])
    assert solver["solref"] == (params.contact_timeconst_s, params.contact_dampratio)
    assert solver["solimp"][:3] == (params.contact_dmin, params.contact_dmax,
                                    params.contact_width_m)
    opt = model.opt
    assert opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP  # explicit damping
    assert opt.noslip_iterations == params.noslip_iterations
    assert opt.noslip_tolerance == pytest.approx(params.noslip_tolerance)
    assert opt.impratio == pytest.approx(params.impratio)


def test_every_scene_parameter_changes_the_compiled_model():
    from dataclasses import fields, replace

    base = Scene().model
    changed = {"contact_timeconst_s": 0.003, "contact_dampratio": 0.7, "contact_dmin": 0.9,
               "contact_dmax": 0.95, "contact_width_m": 0.001, "noslip_tolerance": 1e-8,
               "noslip_iterations": 5, "impratio": 10.0}
    for name, value in changed.items():
        model = Scene(replace(SceneParams(), **{name: value})).model
        differs = [not np.array_equal(getattr(base, a), getattr(model, a))
                   for a in ("pair_solref", "pair_solreffriction", "pair_solimp")]
        differs.append(getattr(base.opt, name, None) != getattr(model.opt, name, None))
        assert any(differs), f"SceneParams.{name} has no effect on the model"
    assert {f.name for f in fields(SceneParams)} >= set(changed)


def _held_creep_um_s(params: SceneParams, margin: float = 3.0) -> float:
    """Lift the box 5 cm at ``margin`` times the critical grip, hold; in-plane creep speed of
    the marker relative to the camera finger (x, z and rim, um/s) over 1.5-4 s."""
    scene = Scene(params)
    critical = params.box_mass_kg * G / (2 * params.friction_mu)
    dt = scene.timestep_s
    half = params.box_size_m / 2
    poses = []
    for i in range(round(4.0 / dt)):
        s = min(max((i * dt - 0.02) / 0.4, 0.0), 1.0)
        scene.set_arm_target(np.array([0.0, 0.0, 0.05 * (10 * s**3 - 15 * s**4 + 6 * s**5)]),
                             np.zeros(3))
        scene.set_grip_force(critical * margin)
        scene.step()
        offset, bx = scene.marker_pose()
        poses.append((offset[0], offset[2], math.atan2(-bx[2], bx[0]) * half))
    poses = np.asarray(poses) * 1e6
    t = np.arange(len(poses)) * dt
    sel = t >= 1.5
    slopes = [np.polyfit(t[sel], poses[sel, j], 1)[0] for j in range(3)]
    return float(math.hypot(slopes[0], slopes[1]) + abs(slopes[2]))


@pytest.mark.parametrize("arm_damping_ns_m", [12.0, 80.0])
def test_a_held_box_does_not_creep(arm_damping_ns_m):
    creep = _held_creep_um_s(SceneParams(arm_damping_ns_m=arm_damping_ns_m))
    assert creep < 0.05, f"held at a 3x friction margin the box creeps {creep:.3f} um/s"


def _relative_motion_um(sim: Simulation, end_s: float, start_s: float) -> np.ndarray:
    """Marker pose relative to the camera finger (x, z, rim in um) from ``start_s`` to
    ``end_s``, minus the pose at ``start_s``."""
    scene = sim.scene
    half = sim.scenario.scene.box_size_m / 2
    poses = []
    sim.advance_to(round(start_s * 1e6))
    while sim.t_us < round(end_s * 1e6):
        sim.advance_to(sim.t_us + sim.step_us)
        offset, bx = scene.marker_pose()
        poses.append((offset[0], offset[2], math.atan2(-bx[2], bx[0]) * half))
    poses = np.asarray(poses) * 1e6
    return poses - poses[0]


def test_the_box_stays_put_between_the_fingers_during_the_50cm_lift():
    sc = make_scenario("load", seed=1)
    lift = sc.moves[0]
    assert lift.delta_m == (0.0, 0.0, 0.5)
    sim = Simulation(sc, seed=1, vision=False)
    rel = _relative_motion_um(sim, lift.end_s + 0.3, lift.start_s)
    worst = float(np.abs(rel).max())
    assert worst < 5.0, f"the box moved {worst:.2f} um relative to the fingers during the lift"


def test_under_vibration_the_contact_moves_as_its_compliance_predicts():
    # noise scenario: 5 N per contact, lifted 50 cm, arm set point shaken 0.2 mm rms (4-40 Hz)
    sc = make_scenario("noise", seed=1, duration_s=3.0, led=False)
    p = sc.scene
    sim = Simulation(sc, seed=1, vision=False)
    scene, d = sim.scene, sim.scene.data
    sim.advance_to(1_500_000)  # the vibration is on (faded in) from here in every version
    rel, gap, acc_y = [], [], []
    half = p.box_size_m / 2
    while sim.t_us < 3_000_000:
        sim.advance_to(sim.t_us + sim.step_us)
        offset, bx = scene.marker_pose()
        rel.append((offset[0], offset[2], math.atan2(-bx[2], bx[0]) * half))
        gap.append(offset[1])
        acc_y.append(d.qacc[scene.vadr_box + 1])
    rel = (np.asarray(rel) - rel[0]) * 1e6
    # Tangential: friction has no position term and the noslip pass makes the sticking
    # contact's tangential acceleration follow aref = -b v: no relative displacement builds
    # up (the prediction is zero, to the solver's tolerance).
    assert float(np.ptp(rel, axis=0).max()) < 0.01, np.ptp(rel, axis=0)
    # Normal: the box's y inertia m a_y is the difference of the two faces' normal forces, so
    # the camera face's penetration swings by m a_y / (2 K), K the face stiffness predicted
    # from solref/solimp: per contact K_i = imp^2 / ((1 - imp) dmax^2 tc^2 zeta^2 A_ii).
    imp, dmax = p.contact_dmin, p.contact_dmax  # penetrations of um: imp stays at dmin
    tc, zeta = p.contact_timeconst_s, p.contact_dampratio
    k_face = 0.0
    for i in range(d.ncon):
        c = d.contact[i]
        geoms = {_geom_name(scene.model, c.geom1), _geom_name(scene.model, c.geom2)}
        if geoms == {"box", "plate_cam"}:
            a_ii = d.efc_diagA[c.efc_address]
            k_face += imp**2 / ((1 - imp) * dmax**2 * tc**2 * zeta**2 * a_ii)
    assert 1e6 < k_face < 3e6  # a real flat acrylic/plastic contact: a few um at 5 N
    predicted_um = p.box_mass_kg * np.std(acc_y) / (2 * k_face) * 1e6
    measured_um = np.std(gap) * 1e6
    assert measured_um == pytest.approx(predicted_um, rel=0.15)
