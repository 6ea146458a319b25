"""Tests of continuum_arm.tables.symbolic and the table cache of continuum_arm.tables.cache.

Paper: Appendix A.2 (the order-11 modal HTM, transcribed independently in conftest.printed_a2_entries),
Appendix A.1 (the curve it is expanded from); the modal order n keeps every term of degree < n of the
Taylor series in the bending angle.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
import sympy as sp

from continuum_arm.model import kinematics
from continuum_arm.tables import cache, symbolic

A1, A2, A3, A4, r = sp.symbols("A1 A2 A3 A4 r", positive=True)
xi = symbolic.xi
l1, l2, l3, L0 = sp.symbols("l1 l2 l3 L0", real=True)
SQRT3 = sp.sqrt(3)
ENTRIES = ["R11", "R12", "R13", "R22", "R23", "R33", "p1", "p2", "p3"]

# A1..A4 in the actuator length changes (Appendix A.2, last line).
A_OF_L = {
    A1: l1**2 + l2**2 + l3**2 - l1 * l2 - l1 * l3 - l2 * l3,
    A2: 2 * l1 - l2 - l3,
    A3: l2 - l3,
    A4: 3 * L0 + l1 + l2 + l3,
}


def printed(printed_a2, name):
    """The printed entry; for R12 the misprint-corrected one (see test_r12_print_has_one_sign_misprint)."""
    return printed_a2["R12_corrected" if name == "R12" else name]


@pytest.fixture(scope="module")
def a2_entries():
    return symbolic.appendix_a2_entries(11)


@pytest.fixture(scope="module")
def taylor_of_a1():
    """Appendix A.1 expanded independently: the entries of Eq. A.1 with the truncated series of order 11.

    cos(theta) = -A2 / (2 sqrt A1), sin(theta) = -sqrt(3) A3 / (2 sqrt A1), lambda = A4 r / (2 sqrt A1),
    x = xi phi = xi 2 sqrt(A1) / (3 r); cos x to x^10, sin x to x^9 (degree < 11).
    """
    root = sp.sqrt(A1)
    c, s_ = -A2 / (2 * root), -SQRT3 * A3 / (2 * root)
    lam = A4 * r / (2 * root)
    x = xi * 2 * root / (3 * r)
    cos_x = sum((-1) ** (k // 2) * x**k / sp.factorial(k) for k in range(0, 11, 2))
    sin_x = sum((-1) ** (k // 2) * x**k / sp.factorial(k) for k in range(1, 11, 2))
    ent = {
        # cos^2 theta cos x + sin^2 theta with sin^2 + cos^2 = 1 (A1..A4 are independent symbols here)
        "R11": 1 + c**2 * (cos_x - 1), "R12": s_ * c * (cos_x - 1), "R13": c * sin_x,
        "R22": 1 + s_**2 * (cos_x - 1), "R23": s_ * sin_x, "R33": cos_x,
        "p1": lam * c * (1 - cos_x), "p2": lam * s_ * (1 - cos_x), "p3": lam * sin_x,
    }
    return {k: sp.expand(v) for k, v in ent.items()}


# --------------------------------------------------------------------------------- Appendix A.2, A1..A4

@pytest.mark.parametrize("name", ENTRIES)
def test_appendix_a2_entries_equal_the_print_term_for_term(name, printed_a2, a2_entries):
    diff = sp.expand(printed(printed_a2, name) - a2_entries[name])
    assert diff == 0, f"[{name}] printed - appendix_a2_entries(11) = {diff}"


@pytest.mark.parametrize("name", ENTRIES)
def test_print_is_the_taylor_series_of_appendix_a1(name, printed_a2, taylor_of_a1):
    """The arbiter for the misprint: the printed entries (R12 corrected) are the A.1 series itself."""
    diff = sp.expand(printed(printed_a2, name) - taylor_of_a1[name])
    assert diff == 0, f"[{name}] printed - Taylor(A.1) = {diff}"


def test_r12_print_has_one_sign_misprint(printed_a2, taylor_of_a1, a2_entries):
    """The paper prints +sqrt(3) A2 A3 A1^4 xi^10 / (837019575 r^10) in [R]_12; the series gives -.

    Everything else in [R]_12 is right, so the literal print differs from the package (and from the
    A.1 series) by exactly twice that term.  A paper slip, not a package defect.
    """
    term = printed_a2["R12_misprinted_term"]
    assert sp.expand(printed_a2["R12"] - a2_entries["R12"] - 2 * term) == 0
    assert sp.expand(printed_a2["R12"] - taylor_of_a1["R12"] - 2 * term) == 0
    assert sp.expand(printed_a2["R12"] - a2_entries["R12"]) != 0


# ----------------------------------------------------------------------------- modal HTM in (u, v, s)

@pytest.fixture(scope="module")
def modal_htm_in_l():
    """modal_section_htm(11) with u = -A2/(3r), v = -A3/(sqrt(3) r), s = A4/3 and A1..A4 in l1, l2, l3."""
    R, p = symbolic.modal_section_htm(11)
    w_of_l = {symbolic.u: -A_OF_L[A2] / (3 * r), symbolic.v: -A_OF_L[A3] / (SQRT3 * r),
              symbolic.s: A_OF_L[A4] / 3}
    R = R.subs(w_of_l, simultaneous=True)
    p = p.subs(w_of_l, simultaneous=True)
    return R, p


@pytest.mark.parametrize("name", ENTRIES)
def test_modal_section_htm_equals_print_in_actuator_lengths(name, printed_a2, modal_htm_in_l):
    R, p = modal_htm_in_l
    ours = p[int(name[1]) - 1] if name[0] == "p" else R[int(name[1]) - 1, int(name[2]) - 1]
    theirs = printed(printed_a2, name).subs(A_OF_L, simultaneous=True)
    diff = sp.expand(ours - theirs)
    assert diff == 0, f"[{name}] modal_section_htm(11) - printed, in l1, l2, l3: {diff}"


def test_modal_section_htm_has_the_printed_symmetries():
    """[R]_21 = [R]_12, [R]_31 = -[R]_13, [R]_32 = -[R]_23 (Appendix A.2), at several orders."""
    for order in (3, 6, 11):
        R, _ = symbolic.modal_section_htm(order)
        assert sp.expand(R[1, 0] - R[0, 1]) == 0, order
        assert sp.expand(R[2, 0] + R[0, 2]) == 0, order
        assert sp.expand(R[2, 1] + R[1, 2]) == 0, order


@pytest.mark.parametrize("order, cos_degree, sin_degree", [(3, 2, 1), (4, 2, 3), (11, 10, 9), (12, 10, 11)])
def test_truncation_keeps_degrees_below_the_order(order, cos_degree, sin_degree):
    """Order n keeps every term of degree < n of cos x and sin x."""
    x = sp.Symbol("x")
    cos_x, sin_x = symbolic.truncated_cos_sin(x, order)
    assert sp.Poly(cos_x, x).degree() == cos_degree
    assert sp.Poly(sin_x, x).degree() == sin_degree
    assert sp.expand(sp.series(sp.cos(x), x, 0, order).removeO() - cos_x) == 0
    assert sp.expand(sp.series(sp.sin(x), x, 0, order).removeO() - sin_x) == 0


def test_lower_orders_converge_to_the_curve_parametric_htm():
    """The order-n modal HTM tends to Eq. A.1 as n grows, at a bent pose (phi = 1.87 rad)."""
    q_i, r_, L0_ = np.array([0.04, 0.0, 0.015]), 0.0125, 0.15
    B, c = kinematics.section_map(r_, L0_)
    w = B @ q_i + c
    errors = []
    for order in range(3, 16):
        R, p = symbolic.modal_section_htm(order)
        f = sp.lambdify((xi, symbolic.u, symbolic.v, symbolic.s), (R, p), "numpy")
        err = 0.0
        for x in (0.25, 0.5, 1.0):
            Rm, pm = f(x, *w)
            T = kinematics.curve_parametric_htm(q_i, x, r_, L0_)
            err = max(err, np.abs(np.array(Rm, float) - T[:3, :3]).max(),
                      np.abs(np.array(pm, float).ravel() - T[:3, 3]).max() / L0_)
        errors.append(err)
    assert all(b < a for a, b in zip(errors, errors[1:])), f"errors by order 3..15: {errors}"
    assert errors[11 - 3] < 1e-4, errors
    assert errors[-1] < 1e-7, errors


# ------------------------------------------------------------------------------------------ table cache

ORDER = 5  # a small order derives in well under a second


def _header(path):
    with np.load(path) as data:
        return json.loads(str(data["header"]))


def test_deriving_into_a_cache_dir_writes_a_table_with_the_inputs_hash(tmp_path):
    tables = cache.load_tables(ORDER, cache_dir=tmp_path, progress=False)
    path = tmp_path / f"modal_order{ORDER}.npz"
    assert path.exists()
    header = _header(path)
    assert header["inputs_hash"] == cache.inputs_hash(ORDER)
    assert header["order"] == ORDER
    assert tables.order == ORDER
    # The derived slice table evaluates to the sympy HTM of that order.
    R, p = symbolic.modal_section_htm(ORDER)
    f = sp.lambdify((xi, symbolic.u, symbolic.v, symbolic.s), (R, p), "numpy")
    w = np.array([1.3, -0.8, 0.17])
    Rt, pt = tables.slice_htm(0.7, w)
    Rs, ps = f(0.7, *w)
    np.testing.assert_allclose(Rt, np.array(Rs, float), rtol=0, atol=1e-14)
    np.testing.assert_allclose(pt, np.array(ps, float).ravel(), rtol=0, atol=1e-14)


def test_a_cached_table_is_read_without_deriving(tmp_path, monkeypatch):
    first = cache.load_tables(ORDER, cache_dir=tmp_path, progress=False)

    def refuse(*args, **kwargs):
        raise AssertionError("derive_tables was called although a current table is cached")

    monkeypatch.setattr(symbolic, "derive_tables", refuse)
    second = cache.load_tables(ORDER, cache_dir=tmp_path, progress=False)
    assert second.header == first.header
    assert (second.coeffs != first.coeffs).nnz == 0
    np.testing.assert_array_equal(second.slice_coeffs, first.slice_coeffs)


def test_a_stale_header_triggers_rederivation(tmp_path, monkeypatch):
    cache.load_tables(ORDER, cache_dir=tmp_path, progress=False)
    path = tmp_path / f"modal_order{ORDER}.npz"
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    header = json.loads(str(arrays["header"]))
    header["inputs_hash"] = "0" * 16
    arrays["header"] = np.array(json.dumps(header))
    np.savez_compressed(path, **arrays)
    assert _header(path)["inputs_hash"] == "0" * 16

    calls = []
    original = symbolic.derive_tables

    def counting(order, *args, **kwargs):
        calls.append(order)
        return original(order, *args, **kwargs)

    monkeypatch.setattr(symbolic, "derive_tables", counting)
    tables = cache.load_tables(ORDER, cache_dir=tmp_path, progress=False)
    assert calls == [ORDER]
    assert _header(path)["inputs_hash"] == cache.inputs_hash(ORDER)
    assert tables.header["inputs_hash"] == cache.inputs_hash(ORDER)


def test_derived_tables_go_to_the_user_cache_not_the_package(tmp_path, monkeypatch):
    monkeypatch.delenv(cache.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.table_path(9) == tmp_path / "xdg" / "continuum-arm" / "modal_order9.npz"
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "mine"))
    assert cache.table_path(9) == tmp_path / "mine" / "modal_order9.npz"


def test_the_shipped_table_is_read_without_a_cached_copy(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("derive_tables was called although the package ships a current table")

    monkeypatch.setattr(symbolic, "derive_tables", refuse)
    assert cache.load_tables(11, cache_dir=tmp_path, progress=False).order == 11
    assert not list(tmp_path.iterdir())


def test_the_shipped_order_11_table_is_current():
    """The table in the package matches symbolic.py; otherwise the first arm would re-derive it there."""
    path = cache.table_path(11, cache.GENERATED_DIR)
    assert path.exists(), path
    assert _header(path)["inputs_hash"] == cache.inputs_hash(11)


# ---------------------------------------------------------------------------------------- modal order


@pytest.mark.parametrize("order", [3, 11, 15, np.int64(7)])
def test_check_order_accepts_integers_from_3(order):
    result = cache.check_order(order)
    assert result == int(order)
    assert type(result) is int


def test_check_order_message():
    with pytest.raises(ValueError, match=r"^order = 2: expected an integer >= 3$"):
        cache.check_order(2)


@pytest.mark.parametrize("order, shown", [(0, "0"), (-11, "-11"), (11.0, "11.0"), (True, "True"),
                                          ("11", "'11'"), (None, "None"), (float("nan"), "nan"),
                                          (np.float64(2.5), "2.5")])
def test_check_order_refuses(order, shown):
    with pytest.raises(ValueError, match=f"order = {shown}: expected an integer >= 3"):
        cache.check_order(order)
