"""The OCP's layout: every quantity where its index table says, every row of g in one named block."""

from __future__ import annotations

import numpy as np
import pytest

from swmrctl.controller import Controller
from swmrctl.config import load_robot
from swmrctl.model import NU, NX


@pytest.fixture(scope="module")
def ocp():
    return Controller(load_robot("tri3"), "clarabel-rti").ocp


def test_index_tables_name_the_symbols(ocp):
    n = ocp.n
    for j in range(ocp.N + 1):  # X is NX x (N+1), its elements named column by column
        assert [str(ocp.w[int(i)]) for i in ocp.state_index[j]] == [f"X_{NX * j + k}" for k in range(NX)]
    assert [str(ocp.w[int(i)]) for i in ocp.input_index[1]] == [f"U_{NU + k}" for k in range(NU)]
    assert [str(ocp.p[int(i)]) for i in ocp.chi_k_index] == [f"chi_k_{k}" for k in range(NX)]
    assert [str(ocp.p[int(i)]) for i in ocp.y_ref_index[2]] == [f"y_ref_{2 * ocp.ny + k}" for k in range(ocp.ny)]
    assert [str(ocp.p[int(i)]) for i in ocp.u_ref_index[0]] == [f"u_ref_{k}" for k in range(NU)]
    assert [str(ocp.p[int(i)]) for i in ocp.sign_index] == [f"s_{k}" for k in range(n)]
    assert [str(ocp.p[int(i)]) for i in ocp.ref_speed_index[2]] == [f"ref_speed_{2 * n + k}" for k in range(n)]
    covered = np.concatenate([ocp.state_index.ravel(), ocp.input_index.ravel()])
    assert sorted(covered) == list(range(ocp.nw))
    covered = np.concatenate([ocp.chi_k_index, ocp.y_ref_index.ravel(), ocp.u_ref_index.ravel(), ocp.sign_index,
                              ocp.ref_speed_index.ravel()])
    assert sorted(covered) == list(range(ocp.np_))


def test_pack_and_unpack_follow_the_tables(ocp):
    rng = np.random.default_rng(0)
    states, inputs = rng.normal(size=(ocp.N + 1, NX)), rng.normal(size=(ocp.N, NU))
    w = ocp.pack(states, inputs)
    np.testing.assert_array_equal(w[ocp.state_index[3]], states[3])
    np.testing.assert_array_equal(w[ocp.input_index[2]], inputs[2])
    back_states, back_inputs = ocp.unpack(w)
    np.testing.assert_array_equal(back_states, states)
    np.testing.assert_array_equal(back_inputs, inputs)
    y_ref, u_ref = rng.normal(size=(ocp.N + 1, ocp.ny)), rng.normal(size=(ocp.N, NU))
    p = ocp.pack_parameters(np.arange(NX), y_ref, u_ref, np.ones(ocp.n))
    np.testing.assert_array_equal(p[ocp.v1_ref_index], y_ref[:, ocp.n + 3])


def test_every_row_of_g_is_in_one_block(ocp):
    rows = np.concatenate([np.arange(b.rows.start, b.rows.stop) for b in ocp.inequality_blocks])
    assert sorted(rows) == list(range(ocp.ng))
    n = ocp.n
    for j in range(ocp.N):
        assert ocp.rows_of("drive_velocity", j).stop - ocp.rows_of("drive_velocity", j).start == n
        assert ocp.rows_of("steer_velocity", j).stop - ocp.rows_of("steer_velocity", j).start == n - 1
    for j in range(1, ocp.N + 1):
        assert set(ocp.inequality_kinds[ocp.rows_of("sign", j)]) == {"sign"}
    with pytest.raises(ValueError):
        ocp.rows_of("sign", 0)  # node 0 is the measured state: no sign rows there


def test_commanded_rows_are_stage_0_with_the_hard_limits(ocp):
    """What the first period commands is checked against the robot's limits, not the shrunk ones of g."""
    bounds = ocp.bounds
    drive, steer = ocp.rows_of("drive_velocity", 0), ocp.rows_of("steer_velocity", 0)
    expected = np.r_[np.arange(drive.start, drive.stop), np.arange(steer.start, steer.stop)]
    np.testing.assert_array_equal(ocp.commanded_rows, expected)
    np.testing.assert_array_equal(ocp.commanded_hi, [bounds.drive_velocity[1]] * ocp.n
                                  + [bounds.steer_velocity[1]] * (ocp.n - 1))
    assert np.all(ocp.ubg[expected] < ocp.commanded_hi)  # g's own bounds are the shrunk ones
    np.testing.assert_array_equal(ocp.lbw[ocp.input_index[:, 0]], bounds.drive_acceleration[0])
    assert np.all(np.isinf(ocp.lbw[ocp.input_index[:, 1]]))  # a_omega is not boxed


def test_sign_rows_are_speeds_with_margins_from_the_planned_reference(ocp):
    """Constraint (8)'s rows are |p_dot_iS| - margin in m/s for every wheel (as squared speeds, m^2/s^2, a slack of
    eps^2 = 1e-4 dropped a whole row for 0.1 of cost, and the NMPC let the joints stop: docs/campaign.md, class A);
    the margin, eps s / (s + eps), takes s from the planned reference's joint speeds (p's `ref_speed`), not from
    Algorithm 1's trajectory, which slows down to rest where the base is ahead of its reference."""
    eps = ocp.settings.sign_epsilon
    g = ocp.functions()["inequality"]
    states = np.zeros((ocp.N + 1, NX))
    states[:, 4] = 0.004  # v_1S: every joint of tri3 at 4 mm/s (a translation along beta_1 = 0)
    w = ocp.pack(states, np.zeros((ocp.N, NU)))
    y_ref = np.zeros((ocp.N + 1, ocp.ny))  # Algorithm 1's trajectory at rest
    cruise = np.full((ocp.N + 1, ocp.n), 0.05)  # the reference's joints at 5 cm/s
    rows = ocp.rows_of("sign", 2)
    margin = eps * 0.05 / (0.05 + eps)
    values = np.asarray(g(w, ocp.pack_parameters(np.zeros(NX), y_ref, np.zeros((ocp.N, NU)), np.ones(ocp.n),
                                                 cruise))).ravel()[rows]
    np.testing.assert_allclose(values, 0.004 - margin, atol=1e-9)
    # without `ref_speeds`, y_ref's own joint speeds: a reference at rest, margin 0
    values = np.asarray(g(w, ocp.pack_parameters(np.zeros(NX), y_ref, np.zeros((ocp.N, NU)), np.ones(ocp.n))))
    np.testing.assert_allclose(values.ravel()[rows], 0.004, atol=1e-6)
