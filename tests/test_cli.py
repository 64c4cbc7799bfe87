"""The ``ratnn`` command line: failures in reproduce, list, certify's input handling (the
end-to-end run of ``reproduce`` is in test_experiments.py)."""

from __future__ import annotations

import json
import sys
import types
from pathlib import Path

import pytest
import torch

from certify import cli
from certify.experiments import EXPERIMENTS, runner

ROOT = Path(__file__).resolve().parent.parent


def reproduce(out: Path, names: list[str]) -> tuple[int, list[dict]]:
    code = cli.main(["reproduce", "--quick", "--no-progress", "--out", str(out), *names])
    return code, json.loads((out / "report.json").read_text())


def test_a_failing_experiment_is_reported_and_the_rest_still_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    broken = types.ModuleType("broken_experiment")

    def run(out: Path, quick: bool):
        raise ArithmeticError("deliberately broken")

    broken.run = run
    fine = types.ModuleType("fine_experiment")
    fine.run = lambda out, quick: [runner.Row("fine", "r", "p", "o", "no certificate", 0.0)]
    for module in (broken, fine):
        monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setitem(EXPERIMENTS, "broken", ("broken_experiment", "always raises"))
    monkeypatch.setitem(EXPERIMENTS, "fine", ("fine_experiment", "one row"))
    code, rows = reproduce(tmp_path, ["broken", "fine"])
    assert code == 1
    assert [r["status"] for r in rows] == ["failed", "no certificate"]
    assert "ArithmeticError: deliberately broken" in rows[0]["note"]
    assert "deliberately broken" in (tmp_path / runner.LOG_FILE).read_text()


def test_unknown_experiment_and_missing_figure(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    assert cli.main(["reproduce", "--out", str(tmp_path), "nosuch"]) == 2
    assert "unknown experiments ['nosuch']" in capsys.readouterr().err
    liar = types.ModuleType("liar_experiment")
    liar.run = lambda out, quick: [runner.Row("liar", "r", "p", "o", "no certificate", 0.0,
                                              figure="never.png")]
    monkeypatch.setitem(sys.modules, "liar_experiment", liar)
    monkeypatch.setitem(EXPERIMENTS, "liar", ("liar_experiment", "claims a figure"))
    code, rows = reproduce(tmp_path, ["liar"])
    assert code == 1 and rows[0]["status"] == "failed" and "never.png" in rows[0]["note"]


def test_list(capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["list"]) == 0
    printed = capsys.readouterr().out
    assert all(name in printed for name in EXPERIMENTS)
    assert "yin2021-pendulum" in printed


def test_entry_point_declared() -> None:
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["scripts"]["ratnn"] == "certify.cli:main"


def test_certify_input_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    weights = tmp_path / "weights.pt"
    torch.save(torch.nn.Linear(2, 1).state_dict(), weights)
    with pytest.raises(cli.CommandError, match="state dict.*torch.save\\(model, path\\)"):
        cli._load_model(weights)
    with pytest.raises(FileNotFoundError, match="no model file"):
        cli._load_model(tmp_path / "missing.pt")
    plant_file = tmp_path / "my_plant.py"
    plant_file.write_text("x = 1\n")
    with pytest.raises(cli.CommandError, match="defines no `plant`"):
        cli._load_plant(str(plant_file))
    plant_file.write_text("def plant():\n    return 'the plant'\n")
    assert cli._load_plant(str(plant_file)) == "the plant"


PLANT_FILE = """
import sympy
from certify import Plant

x, v, u = sympy.symbols("x v u")
plant = Plant((x, v), (u,), [v, x + u], region={"x": (-1.0, 1.0), "v": (-1.0, 1.0)})
"""


def test_certify_a_saved_controller(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    import certify

    plant_file = tmp_path / "plant.py"
    plant_file.write_text(PLANT_FILE)
    paths = {}
    for name, gain in (("stable", -3.0), ("unstable", 3.0)):  # u = gain·(x + v)
        model = torch.nn.Sequential(torch.nn.Linear(2, 1, bias=False)).double()
        with torch.no_grad():
            model[0].weight.fill_(gain)
        paths[name] = tmp_path / f"{name}.pt"
        torch.save(model, paths[name])
    args = ["certify", str(paths["stable"]), "--plant", str(plant_file)]
    if not callable(getattr(certify, "certify", None)):  # this version has no certify()
        assert cli.main(args) == 2
        assert "not available" in capsys.readouterr().err
        return
    one = ["--task", "roa", "--method", "single"]  # the CLI's plumbing, by one fast program
    assert cli.main([*args, "--plot", str(tmp_path / "roa.png"), *one]) == 0
    assert "certified" in capsys.readouterr().out and (tmp_path / "roa.png").is_file()
    assert cli.main(["certify", str(paths["unstable"]), "--plant", str(plant_file)]) == 1
    assert "NOT certified" in capsys.readouterr().out
    saved = tmp_path / "cert.json"
    small = ["--region", "x=-0.5:0.5", "v=-0.25:0.25", *one, "--save", str(saved)]
    assert cli.main([*args, *small]) == 0
    loaded = certify.roa.certificate.read(saved)
    assert loaded.certified and loaded.box == {"x": (-0.5, 0.5), "v": (-0.25, 0.25)}


def test_certify_method_reaches_the_options(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    import certify

    plant_file = tmp_path / "plant.py"
    plant_file.write_text(PLANT_FILE)
    model = torch.nn.Sequential(torch.nn.Linear(2, 1, bias=False)).double()
    torch.save(model, tmp_path / "m.pt")
    seen = []

    def fake(model, plant, task, region, options):
        seen.append(options)
        return certify.Certificate(False, "recorded", task, None, None, (), None)

    monkeypatch.setattr(certify, "certify", fake)
    args = ["certify", str(tmp_path / "m.pt"), "--plant", str(plant_file), "--task", "roa"]
    assert cli.main([*args, "--method", "refine"]) == 1
    assert cli.main(args) == 1
    assert cli.main([*args, "--method", "single"]) == 1
    assert [o.method for o in seen] == ["refine", "auto", "single"]
    assert seen[0].lyapunov_degree is None and "recorded" in capsys.readouterr().out


def test_certify_region_errors() -> None:
    with pytest.raises(cli.CommandError, match="STATE=LO:HI.*theta=-0.3:0.3"):
        cli._region(["theta=-0.3"], ("theta", "omega"))
    with pytest.raises(cli.CommandError, match="missing: \\['omega'\\]"):
        cli._region(["theta=-0.3:0.3"], ("theta", "omega"))
    with pytest.raises(cli.CommandError, match="unknown: \\['phi'\\]"):
        cli._region(["phi=0:1", "theta=-1:1", "omega=-1:1"], ("theta", "omega"))
    assert cli._region(["omega=-1:1", "theta=-0.5:0.5"], ("theta", "omega")) == {
        "theta": (-0.5, 0.5), "omega": (-1.0, 1.0)}


def test_list_prints_whole_sentences() -> None:
    def plant() -> None:
        """The pendulum of the paper's section "Rational
        Approximation" (eq. (ip)). Its box is given.

        More."""

    assert cli._first_line(plant) == ('The pendulum of the paper\'s section "Rational '
                                      'Approximation" (eq. (ip)).')


def test_reproduce_keeps_solver_warnings_in_the_log(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    import warnings

    noisy = types.ModuleType("noisy_experiment")

    def run(out: Path, quick: bool):
        for _ in range(50):
            warnings.warn("overflow encountered in add", RuntimeWarning, stacklevel=1)
        return [runner.Row("noisy", "r", "p", "o", "no certificate", 0.0)]

    noisy.run = run
    monkeypatch.setitem(sys.modules, "noisy_experiment", noisy)
    monkeypatch.setitem(EXPERIMENTS, "noisy", ("noisy_experiment", "warns a lot"))
    code, rows = reproduce(tmp_path, ["noisy"])
    assert code == 0 and "overflow" not in capsys.readouterr().err
    assert "50 × RuntimeWarning overflow encountered in add" in \
        (tmp_path / runner.LOG_FILE).read_text()


def test_help_is_plain_text_and_names_every_flag(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    top = capsys.readouterr().out
    assert "``" not in top and "ratnn certify MODEL.pt" in top
    with pytest.raises(SystemExit):
        cli.main(["certify", "--help"])
    sub = capsys.readouterr().out
    for flag in ("--region", "--save", "--method", "--plant", "--task"):
        assert flag in sub
    usage = (ROOT / "docs" / "api.md").read_text().split("## The `ratnn` command")[1]
    for flag in ("--region", "--save", "--method", "--plot"):
        assert flag in usage


def test_library_messages_use_the_command_flags(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    assert cli._flags("a box: pass region={state: (lo, hi)} or method='single'") == \
        "a box: pass --region STATE=LO:HI ... or --method single"
    plant_file = tmp_path / "plant.py"
    plant_file.write_text(PLANT_FILE.replace(', region={"x": (-1.0, 1.0), "v": (-1.0, 1.0)}',
                                             ""))
    model = torch.nn.Sequential(torch.nn.Linear(2, 1, bias=False)).double()
    torch.save(model, tmp_path / "m.pt")
    assert cli.main(["certify", str(tmp_path / "m.pt"), "--plant", str(plant_file)]) == 2
    err = capsys.readouterr().err
    assert "--region STATE=LO:HI" in err and "['x', 'v']" in err and "region=" not in err
