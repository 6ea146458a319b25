"""`continuum-arm` explains itself: a line per subcommand, help with the real default on every option,
scenario lists taken from the catalog; `params` writes what `build --params` reads; `build` keeps other
arms and orders out of the scenarios' FMU; developer commands refuse outside a source checkout."""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import pytest

from continuum_arm import ArmParameters, checkout, cli
from continuum_arm.tables import cache
from continuum_arm.scenarios import crosscheck, definitions, scenario_names

USER_COMMANDS = {"demo", "build", "params", "build-payload", "derive", "scenario", "check", "identify",
                 "identify-demo", "sweep", "soak", "reach", "workspace", "tracking", "bench"}


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_subcommand_has_a_line_in_the_overview_and_a_description():
    parser = cli.build_parser()
    commands = _subcommands(parser)
    assert set(commands) == USER_COMMANDS
    overview = parser.format_help()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for choice in action._choices_actions:
        assert len(choice.help) > 20, choice.dest
        assert choice.help.split()[0] in overview
    for name, sub in commands.items():
        assert sub.description and len(sub.description) > 30, name


def test_every_option_has_help_and_states_its_real_default():
    for name, sub in _subcommands(cli.build_parser()).items():
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            what = f"{name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help and len(action.help) > 5, what
            if action.option_strings and action.default not in (None, False) and not action.required:
                assert "%(default)s" in action.help, f"{what}: default {action.default!r} not shown"
            elif action.option_strings and action.default is None and not action.required and action.nargs != 0:
                assert "default" in action.help, f"{what}: says nothing of what happens without it"
        sub.format_help()  # every %(default)s formats


def test_scenario_lists_come_from_the_catalog(tmp_path, monkeypatch):
    catalog = tmp_path / "catalog"
    shutil.copytree(definitions.SCENARIO_DIR, catalog, ignore=shutil.ignore_patterns("__pycache__"))
    (catalog / "brand_new.py").write_text((catalog / "planar_bending.py").read_text().replace(
        'name="planar_bending"', 'name="brand_new"'))
    monkeypatch.setattr(definitions, "SCENARIO_DIR", catalog)
    names = scenario_names()
    assert {"payload", "planar_bending", "brand_new"} <= set(names)
    assert definitions.load_scenario("brand_new").events == definitions.load_scenario("planar_bending").events
    commands = _subcommands(cli.build_parser())
    for command in ("scenario", "sweep", "check"):
        text = commands[command].format_help().replace("\n", " ").replace("  ", " ")
        missing = [n for n in names if n not in text]
        assert not missing, f"{command} --help does not list {missing}"


def test_a_scenario_of_ones_own_is_loaded_from_its_path(tmp_path):
    path = tmp_path / "my_steps.py"
    path.write_text("from continuum_arm.scenarios import InputEvent, Scenario\n"
                    "SCENARIO = Scenario(name='my_steps', description='one step', stop_time=1.0,\n"
                    "                    events=(InputEvent(0.0, 'p[1]', 2.0),))\n")
    assert definitions.load_scenario(str(path)).events[0].value == 2.0
    with pytest.raises(ValueError, match="not in the catalog.*payload, planar_bending"):
        definitions.load_scenario("no_such_scenario")


def test_params_writes_the_json_that_build_params_reads(tmp_path, capsys):
    path = tmp_path / "my_arm.json"
    assert cli.main(["params", "--write", str(path)]) == 0
    assert ArmParameters.load_json(path) == ArmParameters.prototype()
    assert f"continuum-arm build --params {path}" in capsys.readouterr().out
    assert cli.main(["params", "--sections", "4"]) == 0
    assert ArmParameters.from_dict(json.loads(capsys.readouterr().out)) == ArmParameters.uniform(4)


@pytest.fixture
def built(monkeypatch, tmp_path):
    """`continuum-arm build` with the builder replaced by a recorder of where it would write."""
    import continuum_arm.fmu.builder as builder

    calls = []
    monkeypatch.setattr(builder, "build_fmu", lambda output, params, order, python: calls.append(
        (Path(output), params.n_sections, order)) or output)
    monkeypatch.chdir(tmp_path)
    return calls


def test_build_keeps_other_arms_and_orders_out_of_the_scenarios_fmu(built, tmp_path, capsys):
    ArmParameters.uniform(2).save_json(tmp_path / "my_arm.json")
    for argv in ([], ["--order", "9"], ["--params", "my_arm.json"], ["--sections", "10"]):
        assert cli.main(["build", *argv]) == 0, argv
    assert built == [(cli.DEFAULT_FMU, 3, 11), (Path("build/ContinuumArm-order9.fmu"), 3, 9),
                     (Path("build/ContinuumArm-my_arm.fmu"), 2, 11), (Path("build/ContinuumArm10.fmu"), 10, 11)]
    assert built[3][0] == definitions.load_scenario("ten_sections").default_fmu  # the scenario's FMU of that arm
    assert "warning" not in capsys.readouterr().err
    assert cli.main(["build", "--order", "9", "-o", str(cli.DEFAULT_FMU)]) == 0
    err = capsys.readouterr().err
    assert f"warning: {cli.DEFAULT_FMU} is the FMU the scenarios run" in err and "not the prototype at order 11" in err


def test_derive_writes_to_the_user_cache_not_the_package(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv(cache.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    shipped = sorted(cache.GENERATED_DIR.iterdir())
    assert cli.main(["derive", "--order", "3"]) == 0
    assert (tmp_path / "continuum-arm" / "modal_order3.npz").is_file()
    assert sorted(cache.GENERATED_DIR.iterdir()) == shipped
    assert str(tmp_path / "continuum-arm" / "modal_order3.npz") in capsys.readouterr().out


def test_write_references_refuses_outside_a_source_checkout(tmp_path, monkeypatch, capsys):
    assert checkout.source_checkout() is not None  # the suite runs in one
    monkeypatch.setattr(checkout, "PACKAGE_DIR", tmp_path / "site-packages" / "continuum_arm")
    assert checkout.source_checkout() is None
    before = {p.name: p.stat().st_mtime_ns for p in crosscheck.DATA_DIR.iterdir()}
    assert crosscheck.references_cli(["--write-references", "planar_bending"]) == 2
    err = capsys.readouterr().err
    assert "needs a source checkout" in err and "--data-dir" in err
    assert {p.name: p.stat().st_mtime_ns for p in crosscheck.DATA_DIR.iterdir()} == before
