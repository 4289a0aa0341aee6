"""psm export (psm.control.export): each written model reloaded, its frequency response
against the source's."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.io import loadmat

from psm.cli import main
from psm.control import export

RPY = (8.5, 0.0, 0.0)
F = np.array([0.05, 1.0, 4.3, 40.0, 400.0, 3000.0])
EPS = np.finfo(float).eps


@pytest.fixture(scope="module")
def models(reference):
    return [export.plant(reference, RPY), export.closed_loop(reference, RPY)]


def _response(a, b, c, d, x):
    return np.array([c @ np.linalg.solve(xk * np.eye(a.shape[0]) - a, b) + d for xk in x])


def _points(m, f):
    return 2j * np.pi * f if m.dt == 0.0 else np.exp(2j * np.pi * f * m.dt)


def _bound(m, f):
    """Round-off of evaluating ``C (x E - A)^-1 B + D`` by two backward-stable solves:
    each ``X = (x E - A)^-1 B`` to ``n eps cond(x E - A)`` relative, so the responses
    differ by at most ``2 n eps cond |C| |X|`` per frequency (2-norms)."""
    n = m.a.shape[0]
    out = []
    for xk in _points(m, f):
        mat = xk * np.eye(n) - m.a
        x = np.linalg.solve(mat, m.b)
        scale = np.linalg.norm(m.c, 2) * np.linalg.norm(x, 2)
        out.append(2 * n * EPS * np.linalg.cond(mat) * scale)
    return np.array(out)


def test_npz_reloads_the_same_model(models, tmp_path):
    for m in models:
        export.write(m, tmp_path)
        back = export.read_npz(tmp_path / f"{m.name}.npz")
        for key in ("a", "b", "c", "d"):
            np.testing.assert_array_equal(getattr(back, key), getattr(m, key))
        assert (back.dt, back.inputs, back.outputs, back.states) == (
            m.dt, m.inputs, m.outputs, m.states,
        )  # fmt: skip
        np.testing.assert_array_equal(back.frequency_response(F), m.frequency_response(F))


def test_mat_reloads_the_same_model(models, tmp_path):
    """MATLAB's file holds the doubles exactly: the response of the reloaded matrices is
    the source's to the round-off of one more evaluation (:func:`_bound`)."""
    for m in models:
        export.write(m, tmp_path)
        z = loadmat(tmp_path / f"{m.name}.mat")
        for key in ("A", "B", "C", "D"):
            np.testing.assert_array_equal(z[key], getattr(m, key.lower()))
        assert float(z["Ts"][0, 0]) == m.dt
        names = [str(x[0]) for x in z["InputName"].ravel()]
        assert names == m.input_labels
        assert [str(x[0]) for x in z["OutputName"].ravel()] == m.output_labels
        got = _response(z["A"], z["B"], z["C"], z["D"], _points(m, F))
        err = np.abs(got - m.frequency_response(F)).max(axis=(1, 2))
        assert np.all(err <= _bound(m, F)), (err, _bound(m, F))


def test_python_control_reloads_with_named_signals(models, tmp_path):
    """python-control's own evaluation of the reloaded system against the source: the
    round-off of two evaluations of one model (:func:`_bound`; measured: equal, python-
    control 0.10 solves the same system by the same LAPACK call)."""
    control = pytest.importorskip("control")
    for m in models:
        export.write(m, tmp_path)
        sys = export.read_python_control(tmp_path / f"{m.name}.npz")
        assert isinstance(sys, control.StateSpace)
        assert sys.input_labels == m.input_labels and sys.output_labels == m.output_labels
        assert sys.state_labels == list(m.states)
        assert sys.dt == (0 if m.dt == 0.0 else m.dt)
        got = np.moveaxis(np.asarray(sys(_points(m, F))), -1, 0)
        err = np.abs(got - m.frequency_response(F)).max(axis=(1, 2))
        assert np.all(err <= _bound(m, F)), (err, _bound(m, F))


def test_closed_loop_is_the_loop_the_engines_step(models, reference):
    """The exported closed loop stepped from rest against psm.control.loop's own
    simulation of the same loop: the standard form ``y = C z + D w`` (``C = C_post A``)
    is the post-step output of the loop (same products regrouped: 1e-12 of the peak)."""
    from psm.control import loop as cl

    m = models[1]
    rng = np.random.default_rng(1)
    w = rng.normal(size=(200, 6))
    ctrl = export.controller_for(reference, RPY, None)
    from psm.model import stability as st

    ss = st.realization(export.linear_model(reference, RPY))
    want = np.hstack(cl.simulate_discrete_loop(cl.discrete_loop(ss, ctrl, m.dt), w))
    z = np.zeros(m.a.shape[0])
    got = np.empty_like(want)
    for k in range(w.shape[0]):
        got[k] = m.c @ z + m.d @ w[k]
        z = m.a @ z + m.b @ w[k]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


def test_cli_export(tmp_path, capsys):
    assert main(["export", "--out", str(tmp_path), "--rpy", "8.5", "0", "0"]) == 0
    out = capsys.readouterr().out
    for name in ("plant.npz", "plant.mat", "closed_loop.npz", "closed_loop.mat"):
        assert (tmp_path / name).is_file() and name in out
