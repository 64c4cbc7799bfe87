"""The ratnn command line: the paper's results, and certificates of your own controllers.

    ratnn reproduce [NAME ...] [--quick] [--out DIR]   # the paper's results into DIR
    ratnn list                                         # experiments, plants, controllers
    ratnn certify MODEL.pt --plant NAME|FILE.py [--region theta=-0.3:0.3 ...] [--save C.json]
                           [--task roa --method auto|refine|single]

``reproduce`` writes the figures, ``report.md`` (ours beside the paper's, one row per
result) and ``ratnn.log``; it exits with status 1 if an experiment failed. ``certify``
exits with status 0 when the certificate holds, 1 when it is refused.
"""

from __future__ import annotations

import argparse
import inspect
import logging
import re
import runpy
import sys
import textwrap
from pathlib import Path
from typing import Any

from certify.errors import CertifyError

log = logging.getLogger(__name__)


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if not logging.getLogger().handlers:  # warnings on the console; the log file gets more
        console = logging.StreamHandler()
        console.setLevel(logging.WARNING)
        console.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        logging.getLogger().addHandler(console)
    try:
        return args.command(args)
    except (CertifyError, KeyError, FileNotFoundError) as error:
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        print(f"ratnn {args.name}: {_flags(str(message))}", file=sys.stderr)
        return 2


class CommandError(CertifyError):
    """A command's input cannot be used; the message says why and what to do."""


# the library's words for its keyword arguments, as this command's flags
_FLAGS = ((r"region=\{state: \(lo, hi\)\}|region=", "--region STATE=LO:HI ..."),
          (r"method='(\w+)'", r"--method \1"), (r"lyapunov_degree=", "--lyapunov-degree "),
          (r"solver=", "--solver "))


def _flags(message: str) -> str:
    """``message`` (of the library, written for Python callers) with this command's flags
    in place of the keyword arguments it names."""
    for pattern, flag in _FLAGS:
        message = re.sub(pattern, flag, message)
    return message


def _parser() -> argparse.ArgumentParser:
    summary, _, usage = __doc__.partition("\n\n")
    parser = argparse.ArgumentParser(prog="ratnn", description=summary,
                                     epilog=textwrap.dedent(usage.split("\n\n")[0]),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(required=True, metavar="COMMAND")

    rep = sub.add_parser("reproduce", help="run the paper's experiments, write report.md")
    rep.add_argument("names", nargs="*", metavar="NAME", help="experiments (default: all)")
    rep.add_argument("--quick", action="store_true",
                     help="the quick setting of `make demo` (at most ~90 s per experiment)")
    rep.add_argument("--out", type=Path, default=Path("out"), help="output folder (out)")
    rep.add_argument("--no-progress", action="store_true", help="no progress bar")
    rep.set_defaults(command=_reproduce, name="reproduce")

    lst = sub.add_parser("list", help="list experiments, plants and published controllers")
    lst.set_defaults(command=_list, name="list")

    cer = sub.add_parser("certify", help="certify a saved controller in closed loop")
    cer.add_argument("model", type=Path, metavar="MODEL.pt",
                     help="a module saved with torch.save(model, path)")
    cer.add_argument("--plant", required=True, metavar="NAME|FILE.py",
                     help="a plant of certify.loops.plants, or a Python file defining `plant` "
                          "(a certify.Plant, or a function of no arguments returning one)")
    cer.add_argument("--task", choices=("stability", "roa"), default="stability")
    cer.add_argument("--lyapunov-degree", type=int, default=None,
                     help="degree of V (default: 2 for one SOS program, 6 refining)")
    cer.add_argument("--method", choices=("auto", "refine", "single"), default="auto",
                     help="--task roa: refinement cell by cell where it applies (auto), "
                          "always (refine), or one SOS program (single); docs/certify.md, "
                          "'Refinement'")
    cer.add_argument("--solver", default="auto")
    cer.add_argument("--plot", type=Path, metavar="FILE.png",
                     help="draw the certified region and trajectories")
    cer.add_argument("--region", nargs="+", metavar="STATE=LO:HI",
                     help="the box of states to certify on (default: the plant's region), "
                          "e.g. --region theta=-0.3:0.3 omega=-0.6:0.6")
    cer.add_argument("--save", type=Path, metavar="FILE.json",
                     help="write the certificate (certify.load reads it back)")
    cer.set_defaults(command=_certify, name="certify")
    return parser


def _reproduce(args: argparse.Namespace) -> int:
    from certify.experiments.runner import LOG_FILE, reproduce

    rows = reproduce(args.names, args.out, args.quick, progress=not args.no_progress)
    failed = [r.experiment for r in rows if r.status == "failed"]
    print(f"{len(rows)} results in {args.out / 'report.md'}"
          + (f"; failed: {', '.join(failed)} (see {args.out / LOG_FILE})" if failed else ""))
    return 1 if failed else 0


def _list(args: argparse.Namespace) -> int:
    from certify import benchmarks
    from certify.experiments import EXPERIMENTS

    print("experiments (ratnn reproduce NAME):")
    for name, (_, description) in EXPERIMENTS.items():
        print(f"  {name:<19} {description}")
    plants = _plant_factories()
    print("plants (ratnn certify MODEL.pt --plant NAME):")
    if plants is None:
        print("  (none in this version: certify.loops.plants is not available)")
    for name, factory in (plants or {}).items():
        print(f"  {name:<19} {_first_line(factory)}")
    print("published controllers (certify.benchmarks.load_controller(NAME)):")
    for name in benchmarks.CONTROLLERS:
        print(f"  {name}")
    return 0


def _certify(args: argparse.Namespace) -> int:
    import certify

    run = getattr(certify, "certify", None)
    if not callable(run) or _plant_factories() is None:
        raise CommandError(
            "not available in this version: it needs certify.certify(model, plant) and "
            "certify.loops.plants, which are not installed")
    model = _load_model(args.model)
    plant = _load_plant(args.plant)
    region = None if args.region is None else _region(args.region, plant.states)
    options = certify.CertifyOptions(lyapunov_degree=args.lyapunov_degree, solver=args.solver,
                                     method=args.method)
    if region is None and getattr(plant, "region", None) is None:
        raise CommandError(f"the plant {args.plant} has no region: pass --region STATE=LO:HI "
                           f"for each of its states {list(plant.states)}")
    cert = run(model, plant, task=args.task, region=region, options=options)
    print(f"{args.task} of {args.model.name} with plant {args.plant}: "
          f"{'certified' if cert.certified else 'NOT certified'} ({_flags(cert.reason)})")
    for label, value in (("gamma", cert.gamma), ("area", cert.area), ("volume", cert.volume)):
        if value is not None:
            print(f"  {label} = {value:.6g}")
    if cert.timings:
        print("  timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in cert.timings.items()))
    if args.save is not None:
        print(f"  saved: {cert.save(args.save)}")
    if args.plot is not None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(6, 5), layout="constrained")
        cert.plot(ax=fig.subplots())
        fig.savefig(args.plot, dpi=120)
        print(f"  figure: {args.plot}")
    return 0 if cert.certified else 1


def _region(items: list[str], states: tuple[str, ...]) -> dict[str, tuple[float, float]]:
    """``["theta=-0.3:0.3", ...]`` as a box; every state of the plant needs one."""
    box = {}
    for item in items:
        name, sep, bounds = item.partition("=")
        lo, sep2, hi = bounds.partition(":")
        try:
            if not (sep and sep2):
                raise ValueError
            box[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise CommandError(f"--region {item!r}: write STATE=LO:HI, e.g. "
                               f"{states[0]}=-0.3:0.3") from None
    unknown = [n for n in box if n not in states]
    missing = [s for s in states if s not in box]
    if unknown or missing:
        raise CommandError(f"--region needs one STATE=LO:HI for each state {list(states)}"
                           + (f"; unknown: {unknown}" if unknown else "")
                           + (f"; missing: {missing}" if missing else ""))
    return {s: box[s] for s in states}


def _load_model(path: Path) -> Any:
    import torch

    if not path.is_file():
        raise FileNotFoundError(f"no model file {path}")
    obj = torch.load(path, map_location="cpu", weights_only=False)  # the user's own file
    if isinstance(obj, torch.nn.Module):
        return obj.eval()
    if isinstance(obj, dict):
        raise CommandError(
            f"{path} holds a state dict, which does not say the architecture; save the "
            "module itself: torch.save(model, path)")
    raise CommandError(f"{path} holds a {type(obj).__name__}, not a torch.nn.Module")


def _load_plant(spec: str) -> Any:
    if spec.endswith(".py"):
        path = Path(spec)
        if not path.is_file():
            raise FileNotFoundError(f"no plant file {path}")
        found = runpy.run_path(str(path)).get("plant")
        if found is None:
            raise CommandError(f"{path} defines no `plant` (a certify.Plant or a function "
                               "of no arguments returning one)")
        return found() if callable(found) and not hasattr(found, "states") else found
    plants = _plant_factories() or {}
    if spec not in plants:
        raise CommandError(f"unknown plant {spec!r}; known: {', '.join(plants) or 'none'} "
                           "(or give a FILE.py defining `plant`)")
    return plants[spec]()


def _plant_factories() -> dict[str, Any] | None:
    """The public plant functions of ``certify.loops.plants`` (None if it is not installed)."""
    try:
        from certify import plants
    except ImportError:
        return None
    names = getattr(plants, "__all__", [n for n in dir(plants) if not n.startswith("_")])
    return {n: getattr(plants, n) for n in names if inspect.isfunction(getattr(plants, n))}


def _first_line(obj: Any) -> str:
    """The first sentence of ``obj``'s docstring (its first paragraph up to a full stop
    before a capital, or a colon), whole, wrapped under the name column."""
    para = " ".join((inspect.getdoc(obj) or "").split("\n\n", 1)[0].split())
    ends = [m.end() for m in re.finditer(r"(?<!\b(?:eq|al|cf|vs))[.:](?= [A-Z]|$)|:(?= )",
                                         para)]
    text = para[: ends[0]].rstrip(":") if ends else para
    return textwrap.fill(text, width=100, initial_indent=" " * 22,
                         subsequent_indent=" " * 22).strip()


if __name__ == "__main__":
    sys.exit(main())
