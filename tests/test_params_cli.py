"""The parameter generator: options from a dataclass, --params FILE.toml, --print-params, and their errors."""
import argparse
import math
from dataclasses import dataclass, field
from typing import Optional

import pytest

from behaviours import params as bp
from drivers.protocol import Stiffness, WrenchLimit
from trees import params_cli


@dataclass(frozen=True)
class Inner:
    #: a nested length (m).
    depth_m: float = 0.002
    count: int = 3


@dataclass(frozen=True)
class Demo:
    #: the step (m), as in Eq. 1 (e.g. 1.5 mm). More words.
    step_m: float = 0.0015
    horizon: int = 200
    tare_first: bool = True
    mode: str = "per-grasp"
    levels: tuple = (5, 5, 5)
    range_m: tuple = (-0.003, 0.003)
    margin_m: Optional[float] = 1e-3
    maybe_levels: Optional[tuple] = None
    stiffness: Optional[Stiffness] = None
    #: guard of every move. Its reflex too.
    limit: WrenchLimit = WrenchLimit(force_n=20.0, torque_nm=2.0)
    inner: Inner = field(default_factory=Inner)
    safety: bp.SafetyParams = field(default_factory=bp.SafetyParams)

    def __post_init__(self):
        if self.horizon < 1:
            raise ValueError(f"Demo.horizon: expected an integer >= 1, got {self.horizon!r}")


def parse(argv, skip=("safety",)):
    parser = argparse.ArgumentParser(prog="demo")
    params_cli.add_params_options(parser, Demo, skip=skip)
    args = parser.parse_args(argv)
    return params_cli.resolve(parser, args, Demo)


def test_no_options_give_the_dataclass_defaults():
    assert parse([]) == Demo()


def test_each_kind_of_field_has_an_option():
    p = parse(["--step-m", "0.002", "--horizon", "7", "--tare-first", "false", "--mode", "once",
               "--levels", "1", "2", "3", "--range-m", "-1", "1", "--margin-m", "none",
               "--maybe-levels", "5", "10", "20", "--stiffness", "300,10", "--limit-force-n", "18",
               "--inner-depth-m", "0.001"])
    assert p.step_m == 0.002 and p.horizon == 7 and p.tare_first is False and p.mode == "once"
    assert p.levels == (1, 2, 3) and p.range_m == (-1.0, 1.0) and isinstance(p.range_m[0], float)
    assert p.margin_m is None and p.maybe_levels == (5, 10, 20)
    assert p.stiffness == Stiffness(300, 10)
    assert p.limit == WrenchLimit(18.0, 2.0) and p.inner == Inner(depth_m=0.001)


def test_skipped_fields_have_no_option():
    with pytest.raises(SystemExit) as e:
        parse(["--safety-retreat-distance-m", "0.1"])
    assert e.value.code == 2


def test_the_help_is_the_fields_comment_and_default(capsys):
    with pytest.raises(SystemExit):
        parse(["--help"])
    out = capsys.readouterr().out
    assert "the step (m), as in Eq. 1 (e.g. 1.5 mm); default 0.0015" in " ".join(out.split())
    assert "guard of every move: force_n; default 20" in " ".join(out.split()) and "--inner-depth-m" in out


@dataclass(frozen=True)
class Outer:
    #: paper: the inner settings, here with another depth.
    inner: Inner = field(default_factory=lambda: Inner(depth_m=0.005))


def test_a_nested_default_the_parent_changes_is_labelled_a_project_default(capsys):
    """Issue 25 item 10: a nested field whose class comment says "paper" but whose default this procedure changes
    (collect_insert's refine_params.z_align) is labelled as the project's choice."""
    parser = argparse.ArgumentParser(prog="outer")
    params_cli.add_params_options(parser, Outer)
    text = " ".join(parser.format_help().split())
    assert "a nested length (m) [here a project default; Inner alone defaults to 0.002]; default 0.005" in text
    assert "count; default 3" in text and "Inner alone defaults to 3" not in text


def test_print_params_then_params_round_trips(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        parse(["--horizon", "9", "--margin-m", "none", "--stiffness", "300,10", "--print-params"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    f = tmp_path / "p.toml"
    f.write_text(text)
    p = parse(["--params", str(f)])
    assert p == Demo(horizon=9, margin_m=None, stiffness=Stiffness(300, 10))
    with pytest.raises(SystemExit):
        parse(["--params", str(f), "--print-params"])
    assert capsys.readouterr().out == text


def test_the_command_line_overrides_the_file(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("horizon = 9\nstep_m = 0.001\n[limit]\nforce_n = 17.0\n")
    p = parse(["--params", str(f), "--horizon", "11"])
    assert p.horizon == 11 and p.step_m == 0.001 and p.limit == WrenchLimit(17.0, 2.0)


def test_nested_fields_that_have_no_option_are_set_by_the_file(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[safety.retreat]\ndistance_m = 0.05\n")
    assert parse(["--params", str(f)]).safety.retreat.distance_m == 0.05


@pytest.mark.parametrize("text, named", [
    ("horizn = 9\n", "'horizn'"),
    ("[inner]\ndepht_m = 0.1\n", "'inner.depht_m'"),
    ("horizon = 'many'\n", "horizon"),
    ("levels = [1, 2]\n", "levels"),
    ("horizon = 0\n", "Demo.horizon"),
    ("horizon = \n", "not TOML"),
])
def test_a_bad_file_is_bad_usage_naming_the_key(tmp_path, capsys, text, named):
    f = tmp_path / "p.toml"
    f.write_text(text)
    with pytest.raises(SystemExit) as e:
        parse(["--params", str(f)])
    assert e.value.code == 2
    assert named in capsys.readouterr().err


def test_a_missing_file_is_bad_usage(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        parse(["--params", str(tmp_path / "nope.toml")])
    assert e.value.code == 2 and "nope.toml" in capsys.readouterr().err


@pytest.mark.parametrize("argv, named", [
    (["--horizon", "1.5"], "--horizon"),
    (["--step-m", "far"], "--step-m"),
    (["--tare-first", "maybe"], "--tare-first"),
    (["--stiffness", "300"], "--stiffness"),
    (["--limit-force-n", "-1"], "WrenchLimit.force_n"),
])
def test_a_bad_option_is_bad_usage_naming_it(capsys, argv, named):
    with pytest.raises(SystemExit) as e:
        parse(argv)
    assert e.value.code == 2 and named in capsys.readouterr().err


def test_infinite_values_round_trip():
    p = Demo(limit=WrenchLimit(20.0, math.inf))
    f = params_cli.to_toml(p)
    import tomllib
    assert tomllib.loads(f)["limit"]["torque_nm"] == math.inf


def test_setup_logging_writes_the_console_and_a_run_log(tmp_path, capsys):
    log = params_cli.setup_logging("demo", tmp_path)
    log.info("phase 1 done")
    assert capsys.readouterr().out == "phase 1 done\n"
    assert "phase 1 done" in (tmp_path / "demo.log").read_text()
    params_cli.setup_logging("demo")  # a second run in the process: no duplicate lines
    log.info("again")
    assert capsys.readouterr().out == "again\n"
