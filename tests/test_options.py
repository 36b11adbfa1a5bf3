"""PETSc options in one scope (:mod:`pnm_petsc.solver.options`): the user's options win, and
what a run sets is gone after it; the choices both physics share."""

import pytest
from petsc4py import PETSc

from pnm_petsc.solver.options import (
    DIRECT_MAX_PORES,
    SERIAL_DIRECT_MAX_PORES,
    SOLID_REDUNDANT_MAX_PORES,
    LagBudget,
    OptionsScope,
    TemporaryOption,
    factor_choice,
    option_items,
    with_defaults,
)

pytestmark = pytest.mark.unit


def test_option_items_read_mappings_and_command_lines():
    assert option_items("-pressure_pc_type gamg -mech_snes_monitor -x -1e-3") == [
        ("pressure_pc_type", "gamg"), ("mech_snes_monitor", None), ("x", "-1e-3")]
    assert option_items({"-a": True, "b": False, "c": 3}) == [("a", None), ("b", "false"),
                                                               ("c", "3")]
    assert option_items(None) == []
    with pytest.raises(ValueError, match="not an option name"):
        option_items("gamg")


def test_a_scope_puts_its_options_in_and_restores_the_database():
    db = PETSc.Options()
    db.setValue("test_scope_kept", "before")
    try:
        with OptionsScope({"test_scope_kept": "inside", "test_scope_new": "1"}):
            assert db.getString("test_scope_kept") == "inside"
            assert db.getString("test_scope_new") == "1"
        assert db.getString("test_scope_kept") == "before"
        assert not db.hasName("test_scope_new")
    finally:
        db.delValue("test_scope_kept")


def test_defaults_yield_to_the_users_options_and_leave_nothing_behind():
    opts = PETSc.Options("test_wd_")
    ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
    ksp.setOptionsPrefix("test_wd_")
    try:
        with_defaults(ksp, "test_wd_", {"ksp_type": "gmres"})
        assert ksp.getType() == "gmres" and not opts.hasName("ksp_type")
        with OptionsScope({"test_wd_ksp_type": "bcgs"}):  # the user's choice wins
            with_defaults(ksp, "test_wd_", {"ksp_type": "gmres"})
            assert ksp.getType() == "bcgs"
        release = with_defaults(ksp, "test_wd_", {"pc_type": "jacobi"}, at_setup=("pc_type",))
        assert opts.hasName("pc_type")  # kept until the solver is set up
        release()
        assert not opts.hasName("pc_type")
    finally:
        ksp.destroy()


def test_a_temporary_option_is_as_it_was_after():
    opts = PETSc.Options("test_tmp_")
    with TemporaryOption("test_tmp_", "snes_linesearch_type", "cp") as option:
        assert option.before is None and opts.getString("snes_linesearch_type") == "cp"
    assert not opts.hasName("snes_linesearch_type")
    opts.setValue("snes_linesearch_type", "l2")
    try:
        with TemporaryOption("test_tmp_", "snes_linesearch_type", "cp") as option:
            assert option.before == "l2"
        assert opts.getString("snes_linesearch_type") == "l2"
    finally:
        opts.delValue("snes_linesearch_type")


def test_the_factor_choice_by_size_is_one_rule():
    assert factor_choice(80 * 80, 1) == "serial"
    assert factor_choice(80 * 80, 2) == "redundant"
    assert factor_choice(DIRECT_MAX_PORES + 1, 1) is None
    assert factor_choice(DIRECT_MAX_PORES + 1, 1, SERIAL_DIRECT_MAX_PORES) == "serial"
    assert factor_choice(DIRECT_MAX_PORES + 1, 2, SERIAL_DIRECT_MAX_PORES) is None
    assert factor_choice(SERIAL_DIRECT_MAX_PORES + 1, 1, SERIAL_DIRECT_MAX_PORES) is None
    # the axial solid's chains: a redundant ICC on several ranks up to 1024 x 1024
    assert factor_choice(1024 * 1024, 2, parallel_max=SOLID_REDUNDANT_MAX_PORES) == "redundant"
    assert factor_choice(1024 * 1025, 2, parallel_max=SOLID_REDUNDANT_MAX_PORES) is None


def test_the_lag_budget_rebuilds_once_the_lost_iterations_add_up():
    lag = LagBudget(5)
    assert lag.take()  # a first build
    lag.record(4, True)
    for its in (5, 6, 7):  # 1 + 2 + 3 = 6 extra iterations over the 4 of the fresh build
        assert not lag.take()
        lag.record(its, False)
    assert lag.take()  # 6 > 5: rebuild
    lag.record(3, True)
    assert not lag.take()
    lag.refresh()
    assert lag.take() and not lag.take()  # a refresh is taken once
    assert LagBudget(0).take() and not LagBudget(0).enabled  # 0: rebuild at every use
