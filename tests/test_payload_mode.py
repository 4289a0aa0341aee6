"""The optional payload mode (``[payload_mode]``) and the shipped mirror variant: the URDF
splits the whole payload exactly, the hinges are sprung for the declared frequency, bad
input is refused, Pinocchio's linearization carries the mode (and tends to the rigid
reference as the mode stiffens), the exact linear model locks it, and both time-domain
engines ring it at the linearization's frequency."""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from scipy.linalg import eigh

from psm.design import (
    PAYLOAD_MODE_AXES,
    Design,
    design_from_dict,
    mirror_design,
    shipped_design_text,
)
from psm.engines import pinocchio_dynamics as pd
from psm.engines import pybullet as pb_engine
from psm.engines import pybullet_dynamics as pb_dynamics
from psm.engines.pinocchio import PinocchioModel
from psm.engines.pinocchio_sim import Simulator
from psm.errors import DesignError, EngineError
from psm.model.dynamics import appendix_a_model
from psm.model.inertia import platform_inertia, spatial_inertia
from psm.signals.excitation import support_wrench
from psm.signals.statespace import StateSpace
from psm.urdf import read_springs, write_urdf

DT = 1e-4
#: Record of the ringing tests [s]: 60 periods of the ~300 Hz mode, which decays to 2 %.
RING = 0.2
#: Hinge rate of the kick [rad/s]: a 0.5 urad swing, deep in the linear range.
KICK = 1e-3


@pytest.fixture(scope="module")
def mirror() -> Design:
    return mirror_design()


def _closed(design: Design, path: Path) -> tuple[PinocchioModel, np.ndarray]:
    m = PinocchioModel(write_urdf(design, path))
    coarse = appendix_a_model(design, np.zeros(3)).coarse
    return m, m.solve_closed_loop(np.r_[coarse, 0.0, 0.0, 0.0]).q


@pytest.fixture(scope="module")
def pin_mirror(tmp_path_factory, mirror):
    return _closed(mirror, tmp_path_factory.mktemp("mode") / "mirror.urdf")


@pytest.fixture(scope="module")
def pin_reference(tmp_path_factory, reference):
    return _closed(reference, tmp_path_factory.mktemp("mode") / "reference.urdf")


# -- the design ----------------------------------------------------------------------------


def test_the_variant_is_the_reference_plus_a_payload_mode(reference, mirror):
    """mirror.toml is reference.toml (every table but [design]) plus [payload_mode]: a
    test that fails when one is edited without the other."""
    ref = tomllib.loads(shipped_design_text("reference"))
    mir = tomllib.loads(shipped_design_text("mirror"))
    assert set(mir) - set(ref) == {"payload_mode"}
    for key in set(ref) - {"design"}:
        assert mir[key] == ref[key], key
    assert reference.payload_mode is None and mirror.payload_mode is not None
    assert mirror.name == "mirror"


def test_rest_and_part_at_rest_are_the_whole_payload(pin_mirror, mirror):
    """Pinocchio's composite inertia of everything the platform carries (crba, hinges at
    zero, LOCAL: about the platform origin in P axes), built from the URDF's payload rest
    and the mirror link, is the analytic M_p (whole rigid payload) to round-off; less the
    platform and sockets (from the design) it is [parts.payload]: mass, centre of mass and
    inertia. Round-off: entries ~0.4 kg*m^2 summed from ~10 bodies, ~1e-15."""
    m, _ = pin_mirror
    q = m.neutral()
    data = m.model.createData()
    pin.crba(m.model, data, q)
    carried = data.Ycrb[m.joint_id("platform_float")]
    np.testing.assert_allclose(carried.matrix(), platform_inertia(mirror), rtol=0, atol=1e-14)
    p = mirror.parts
    payload = carried - pin.Inertia(p.platform.mass, p.platform.com, p.platform.inertia)
    socket = pin.Inertia(p.s_socket.mass, p.s_socket.com, p.s_socket.inertia)
    for leg in mirror.legs:
        payload = payload - pin.SE3(np.eye(3), leg.platform_joint).act(socket)
    assert payload.mass == pytest.approx(p.payload.mass, rel=1e-15)
    np.testing.assert_allclose(payload.lever, p.payload.com, rtol=0, atol=1e-16)
    np.testing.assert_allclose(payload.inertia, p.payload.inertia, rtol=0, atol=1e-15)


def test_the_hinge_springs_give_the_declared_frequency(pin_mirror, mirror):
    """With the rest of the payload held, each hinge is a one-degree-of-freedom oscillator
    of inertia M[v, v] (Pinocchio's crba diagonal, the other joints held) and the URDF's
    stiffness: sqrt(k / M) / (2 pi) is the declared frequency to round-off, and the URDF's
    damping is 2 zeta sqrt(k M) (the numbers read back from the file)."""
    m, _ = pin_mirror
    mode = mirror.payload_mode
    mass = m.tree_mass_matrix(m.neutral())
    springs = {s.joint: s for s in read_springs(m.urdf_path)}
    for joint in mode.joint_names:
        i = m.v_index(joint)
        inertia, k = mass[i, i], springs[joint].stiffness
        c = float(m.model.damping[i])
        np.testing.assert_allclose(np.sqrt(k / inertia) / (2 * np.pi), mode.frequency, rtol=1e-14)
        np.testing.assert_allclose(c, 2 * mode.damping_ratio * np.sqrt(k * inertia), rtol=1e-14)


# -- refusals ------------------------------------------------------------------------------


def _mirror_tables() -> dict[str, Any]:
    return tomllib.loads(shipped_design_text("mirror"))


_PAYLOAD_COM = [0.005, -0.003, 0.16]


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"part": {"mass": 20.0}}, "payload_mode.part.mass", "lighter than parts.payload.mass"),
        ({"part": {"mass": 14.89}}, "payload_mode.part.mass", "lighter than"),
        ({"part": {"mass": 0.0}}, "payload_mode.part.mass", "positive mass"),
        # a part at the payload's centre of mass taking more than its moment about x
        (
            {"part": {"com": _PAYLOAD_COM, "inertia": {"ixx": 0.22, "iyy": 0.22, "izz": 0.05}}},
            "payload_mode.part.inertia",
            "positive definite",
        ),
        # ... leaving a rest with moments (0.015, 0.028, 0.108): I3 > I1 + I2
        (
            {"part": {"com": _PAYLOAD_COM, "inertia": {"ixx": 0.2, "iyy": 0.2, "izz": 0.01}}},
            "payload_mode.part.inertia",
            "triangle inequality",
        ),
        ({"frequency": 0.0}, "payload_mode.frequency", "positive"),
        ({"frequency": -300.0}, "payload_mode.frequency", "positive"),
        ({"damping_ratio": -0.01}, "payload_mode.damping_ratio", "[0, 1)"),
        ({"damping_ratio": 1.0}, "payload_mode.damping_ratio", "[0, 1)"),
        ({"name": "2nd_mirror"}, "payload_mode.name", "a letter then"),
        ({"name": "f4_socket"}, "payload_mode.name", "already a link or joint"),
        ({"name": "payload"}, "payload_mode.name", "already a link or joint"),
        ({"root": [0.0, 0.35]}, "payload_mode.root", "list of 3"),
        ({"axis": [1.0, 0.0, 0.0]}, "payload_mode.axis", "unknown field"),
    ],
)
def test_bad_payload_modes_are_refused(change, field, words):
    tables = _mirror_tables()
    for key, value in change.items():
        if key == "part":
            tables["payload_mode"]["part"].update(value)
        else:
            tables["payload_mode"][key] = value
    with pytest.raises(DesignError) as info:
        design_from_dict(tables)
    assert info.value.field == field
    assert words in info.value.rule


# -- Pinocchio's linear models -------------------------------------------------------------


def _poles(ss: StateSpace) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies [Hz] and damping ratios of the oscillating poles (upper half-plane)."""
    ev = np.linalg.eigvals(ss.a)
    ev = ev[ev.imag > 1e-9]
    return np.abs(ev) / (2 * np.pi), -ev.real / np.abs(ev)


def free_free_frequencies(design: Design) -> np.ndarray:
    """The mode's frequencies [Hz] with the rest of the payload, the platform and the
    sockets a free rigid body (no legs): the recoil raises them above the declared
    (rest-held) frequency. From the design alone (psm.model.inertia, numpy)."""
    mode = design.payload_mode
    whole = platform_inertia(design)  # about the platform origin, P axes
    part = spatial_inertia(mode.part.mass, mode.part.com, mode.part.inertia)
    hinges = np.column_stack([np.r_[np.cross(mode.root, a), a] for _, a in PAYLOAD_MODE_AXES])
    coupling = part @ hinges
    i_eff = hinges.T @ coupling - coupling.T @ np.linalg.solve(whole, coupling)
    return np.sqrt(eigh(np.diag(mode.stiffness()), i_eff, eigvals_only=True)) / (2 * np.pi)


def test_the_linearization_carries_the_mode(pin_mirror, pin_reference, mirror):
    """The variant's state space has two more coordinates (``pm_*``, four states) and a
    pair of lightly damped poles that the reference lacks (none within a factor 3 of
    300 Hz). Where: above the declared 300 Hz (the rest-held frequency) and below the
    bound with the rest free (~317 Hz): at 300 Hz, fifty times the suspension modes, the
    fine legs hardly hold the platform, the three locked coarse legs partly do. Damping:
    the hinge dampers are stiffness-proportional on the mode (c = 2 zeta k / w0), so a pole
    at w has zeta w / w0; the fine dampers see the platform's recoil, at most m r / M =
    6 mm per rad of hinge (0.6 kg at 0.167 m against 17 kg), which puts at most
    3 c_f (6e-3)^2 / c = 4e-3 of the damping there: 1 % allowed."""
    mode = mirror.payload_mode
    ss = pd.locked_linearization(*pin_mirror)
    ss_ref = pd.locked_linearization(*pin_reference)
    assert ss.a.shape[0] == ss_ref.a.shape[0] + 4
    assert {s for s in ss.states if s.startswith("pm_")} == {f"pm_{j}" for j in mode.joint_names}
    f, zeta = _poles(ss)
    band = (f > mode.frequency / 3) & (f < 3 * mode.frequency)
    assert band.sum() == 2
    f_ref, _ = _poles(ss_ref)
    assert not np.any((f_ref > mode.frequency / 3) & (f_ref < 3 * mode.frequency))
    upper = free_free_frequencies(mirror)
    assert np.all(f[band] > mode.frequency) and np.all(f[band] < upper.max())
    np.testing.assert_allclose(zeta[band], mode.damping_ratio * f[band] / mode.frequency, rtol=1e-2)


def _stiffened(design: Design, frequency: float) -> Design:
    return replace(design, payload_mode=replace(design.payload_mode, frequency=frequency))


def test_a_stiff_mode_tends_to_the_rigid_reference(tmp_path, pin_reference, mirror):
    """Made stiff, the mode's responses (platform rotation, base motion and acceleration
    per support wrench; platform, base and fine motion per fine force, 0.1-1000 Hz) tend
    to the rigid reference's: a mode at f_m adds its quasi-static flexibility, a relative
    (f / f_m)^2 times its participation (< 1), so the difference is below (1 kHz / f_m)^2
    and falls a hundredfold per decade of f_m, from 30 to 300 kHz, to the next order in
    (f / f_m)^2: (1 kHz / 30 kHz)^2 = 1.1e-3 relative, so 3e-3 is allowed on the ratio
    (the responses' round-off, below 1e-12 of them, does not enter)."""
    f = np.logspace(-1, 3, 40)
    pairs = [
        ("platform", "wrench"),
        ("base", "wrench"),
        ("base_acc", "wrench"),
        ("platform", "fine_force"),
        ("base", "fine_force"),
        ("fine", "fine_force"),
    ]
    ss_ref = pd.locked_linearization(*pin_reference)
    want = {p: ss_ref.frequency_response(f, *p) for p in pairs}
    worst = []
    for f_m in (3e4, 3e5):
        ss = pd.locked_linearization(*_closed(_stiffened(mirror, f_m), tmp_path / f"{f_m:g}.urdf"))
        rel = []
        for p in pairs:
            got = ss.frequency_response(f, *p)
            norm = np.linalg.norm(want[p], 2, axis=(1, 2))
            rel.append(np.max(np.linalg.norm(got - want[p], 2, axis=(1, 2)) / norm))
        assert max(rel) < (f[-1] / f_m) ** 2, (f_m, rel)
        worst.append(np.array(rel))
    np.testing.assert_allclose(worst[1] / worst[0], 1e-2, rtol=3e-3)


def test_the_exact_linear_model_locks_the_mode(pin_mirror, pin_reference):
    """The exact linear model has no slot for the mode: locked at zero, the payload is the
    reference's rigid payload, so every matrix is the reference's to round-off (1e-12 of
    the entries, as the other reduced-matrix checks)."""
    got = pd.exact_linear_model(*pin_mirror)
    want = pd.exact_linear_model(*pin_reference)
    for name in ("m_ef", "m_efb", "m_eb", "k_f", "c_f", "j_theta_f", "j_theta_b"):
        a, b = getattr(got, name), getattr(want, name)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max(), err_msg=name)
    assert got.support.names == want.support.names
    for name in ("m_b", "m_b12", "m_b22", "k_bm", "c_bm"):
        a, b = getattr(got.support, name), getattr(want.support, name)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max(), err_msg=name)


# -- the time-domain engines ---------------------------------------------------------------


def ring(x: np.ndarray, dt: float) -> tuple[float, float, float]:
    """Frequency [Hz] and decay rate [1/s] of a ringing record ``x`` (one dominant mode),
    and the time span [s] they were measured over: zero crossings interpolated linearly
    between samples, a line through their times (half periods); a line through the log of
    the largest |x| of each half period (the envelope)."""
    s = np.sign(x)
    k = np.flatnonzero(s[:-1] * s[1:] < 0)
    times = (k + x[k] / (x[k] - x[k + 1])) * dt
    n = np.arange(times.size)
    half_period = np.polyfit(n, times, 1)[0]
    peaks = np.array([np.abs(x[a + 1 : b + 1]).max() for a, b in itertools.pairwise(k)])
    centres = 0.5 * (times[:-1] + times[1:])
    decay = -np.polyfit(centres, np.log(peaks), 1)[0]
    return 1.0 / (2.0 * half_period), float(decay), float(times[-1] - times[0])


def semi_implicit_euler_pole(f: float, zeta: float, dt: float) -> tuple[float, float]:
    """Frequency [Hz] and decay rate [1/s] with which semi-implicit Euler at ``dt`` rings
    an oscillator of frequency ``f`` [Hz] and damping ratio ``zeta`` (both engines'
    integrator): the roots of z^2 - (2 - 2 zeta w dt - (w dt)^2) z + (1 - 2 zeta w dt)."""
    w = 2 * np.pi * f
    z = np.roots([1.0, -(2 - 2 * zeta * w * dt - (w * dt) ** 2), 1 - 2 * zeta * w * dt])
    z = z[np.argmax(z.imag)]
    return float(np.angle(z) / (2 * np.pi * dt)), float(-np.log(np.abs(z)) / dt)


@pytest.fixture(scope="module")
def expected_ring(pin_mirror) -> tuple[float, float]:
    """The linearization's mode (the pole pair near 300 Hz, 0.01 Hz apart, one frequency
    at this record's resolution) as semi-implicit Euler rings it."""
    f, zeta = _poles(pd.locked_linearization(*pin_mirror))
    near = np.argsort(np.abs(f - 300.0))[:2]
    return semi_implicit_euler_pole(float(f[near].mean()), float(zeta[near].mean()), DT)


#: Content of a ringing record that is not the mode (the suspension's slow recoil): 5e-4
#: of the first swing, 1.4 % of the last one 0.2 s later (measured by a damped-sine fit);
#: allowed twice that.
OTHER_CONTENT = 3e-2


def _check_ring(x: np.ndarray, expected: tuple[float, float], mirror: Design) -> None:
    """The kicked hinge rings at the expected (discretized) pole. Tolerances: each
    interpolated crossing time is good to a step (the slow content shifts it by at most
    OTHER_CONTENT / w, a tenth of a step), so the half period of the line over a span T
    is good to 2 dt / T relative. Each sampled peak lies within half a step of the true
    one, low by at most b = 1 - cos(w dt / 2), and the slow content moves it by at most
    OTHER_CONTENT: the line through the log of the peaks tilts by at most twice their sum
    over T. The declared 300 Hz (rest held) lies outside: the engines ring the coupled
    mode."""
    f, decay, span = ring(x, DT)
    f_want, decay_want = expected
    assert abs(f / f_want - 1.0) < 2 * DT / span
    peak_error = 1.0 - np.cos(np.pi * f_want * DT)
    assert abs(decay - decay_want) < 2 * (peak_error + OTHER_CONTENT) / span
    assert abs(f / mirror.payload_mode.frequency - 1.0) > 4 * DT / span


def test_pinocchio_rings_the_mode(pin_mirror, mirror, expected_ring):
    """A kick of the x hinge (everything else at rest) in the Pinocchio simulator."""
    sim = Simulator(*pin_mirror)
    h = sim.run(np.zeros((round(RING / DT), 6)), dt=DT, kick={"secondary_mirror_x": KICK})
    assert h.payload_mode.shape == (h.samples, 2)
    x = h.payload_mode[:, 0]
    assert np.abs(h.payload_mode[:, 1]).max() < 1e-2 * np.abs(x).max()  # x and y uncoupled
    _check_ring(x, expected_ring, mirror)
    with pytest.raises(EngineError, match="kick"):
        sim.run(np.zeros((10, 6)), dt=DT, kick={"f4_slide": 1e-3})


def test_pybullet_rings_the_mode(tmp_path, mirror, expected_ring):
    """The same kick in PyBullet, after settling with the hinges held: they start at their
    springs' zero, the platform on the analytic pose."""
    coarse = appendix_a_model(mirror, np.zeros(3)).coarse
    path = write_urdf(mirror, tmp_path / "mirror.urdf")
    with pb_engine.PyBulletModel(path, fixed_support=False) as model:
        assert model.payload_joint_names == mirror.payload_mode.joint_names
        h = pb_dynamics.run(
            model,
            coarse,
            np.zeros((round(RING / DT), 6)),
            dt=DT,
            settle_damping=3000.0,
            kick={"secondary_mirror_x": KICK},
        )
        with pytest.raises(EngineError, match="kick"):
            pb_dynamics.run(model, coarse, np.zeros((10, 6)), dt=DT, settle_damping=3000.0,
                            kick={"f4_slide": 1e-3})  # fmt: skip
    x = h.payload_mode[:, 0]
    assert np.abs(h.payload_mode[:, 1]).max() < 1e-2 * np.abs(x).max()
    _check_ring(x, expected_ring, mirror)


def test_both_engines_run_the_variant_under_the_disturbance(tmp_path, pin_mirror, mirror):
    """A short passive run of the variant under the design's support wrench: no error,
    closures shut, the hinges move well above the engines' no-input floor (~1e-15 rad,
    dynamics.time_response_engines), and both engines move them alike: the same
    semi-implicit Euler step, differing by their closure solvers only (~1e-7 of the
    motion in dynamics.time_response_engines); 1e-4 leaves three decades."""
    w = support_wrench(mirror.disturbance, stream=1, duration=0.05)
    h_pin = Simulator(*pin_mirror).run(w.wrench, dt=w.dt)
    coarse = appendix_a_model(mirror, np.zeros(3)).coarse
    with pb_engine.PyBulletModel(write_urdf(mirror, tmp_path / "m.urdf"), fixed_support=False) as m:
        h_pb = pb_dynamics.run(m, coarse, w.wrench, dt=w.dt, settle_damping=3000.0)
    for h in (h_pin, h_pb):
        assert h.ended is None and h.samples == len(w.wrench)
        assert np.all(np.isfinite(h.payload_mode)) and np.abs(h.payload_mode).max() > 1e-10
    diff = np.linalg.norm(h_pb.payload_mode - h_pin.payload_mode)
    assert diff < 1e-4 * np.linalg.norm(h_pin.payload_mode)
