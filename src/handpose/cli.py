"""Command-line interface: ``handpose solve``, ``view``, ``objects``, ``hands``.

Exit codes: 0 success; 2 bad input (one ``error: ...`` line on stderr); 3 a valid request
that cannot be realized (the JSON is still written); 4 a numerical failure (a bug, with an
``error:`` line too). Anything else is a bug.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import warnings
from pathlib import Path
from typing import Any, NoReturn

EXIT_OK, EXIT_INPUT, EXIT_UNREALIZED = 0, 2, 3
PLOT_FORMATS = (".png", ".pdf", ".svg")
PROGRESS_AFTER = 1.0  # [s] a plan that ends sooner shows no progress bar

# options whose values may start with '-' (negative coordinates)
_SIGNED_VALUE_OPTIONS = ("--contacts", "--posture", "--mu")
_NUMBER_START = re.compile(r"^-[\d.]")


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit with code 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"error: {message} (see '{self.prog} --help')\n")
        sys.exit(EXIT_INPUT)


def _join_signed_values(argv: list[str]) -> list[str]:
    """Let ``--contacts -0.02,0,0;...`` work like ``--contacts=-0.02,0,0;...``."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in _SIGNED_VALUE_OPTIONS and i + 1 < len(argv) and _NUMBER_START.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _add_inputs(p: argparse.ArgumentParser, contacts: bool = True) -> None:
    from handpose import inputs as d  # the defaults and ranges, stated once

    p.add_argument("scene", nargs="?", metavar="SCENE.toml", help="scene file (flags override it)")
    p.add_argument("--object", metavar="PATH|NAME", help="mesh file, object TOML or shipped name")
    p.add_argument("--scale", type=float, metavar="S", help="mesh units -> metres (0.001 for mm)")
    mass = p.add_mutually_exclusive_group()
    mass.add_argument("--mass", type=float, metavar="KG", help="object mass [kg]")
    mass.add_argument(
        "--density",
        type=float,
        metavar="KG_M3",
        help=f"uniform density [kg/m^3] (default {d.DEFAULT_DENSITY:g} when no mass is known)",
    )
    if contacts:
        p.add_argument(
            "--contacts",
            metavar="'x,y,z;x,y,z;x,y,z'",
            help="contact points in the mesh frame after scaling [m]",
        )
        p.add_argument(
            "--posture",
            metavar="PHI,THETA",
            help="evaluate at the paper's angles [deg] instead of optimizing",
        )
        p.add_argument(
            "--method",
            choices=("closed_form", "numeric"),
            help="frictionless optimum: the theorem (closed_form) or a numeric search "
            f"(default {d.DEFAULT_METHOD})",
        )
    p.add_argument(
        "--gravity", type=float, metavar="G", help=f"gravity [m/s^2] (default {d.DEFAULT_GRAVITY:g})"
    )
    p.add_argument(
        "--mu",
        metavar="MU[,MU,...]",
        help="Coulomb friction coefficient, one or one per contact: fingers that only push "
        "(default: the paper's frictionless model)",
    )
    p.add_argument(
        "--margin",
        type=float,
        metavar="S",
        help=f"friction safety factor S in [{d.MARGIN[0]:g}, {d.MARGIN[1]:g}]: every contact keeps "
        f"|f_t| <= mu f_n / S (with --mu; default {d.DEFAULT_MARGIN:g})",
    )
    p.add_argument(
        "--min-normal",
        type=float,
        metavar="FN",
        help=f"every contact pushes at least FN newtons: a squeeze (with --mu; default "
        f"{d.DEFAULT_MIN_NORMAL_WEIGHTS:g} M g, at most {d.MIN_NORMAL_WEIGHTS[1]:g} M g)",
    )
    p.add_argument(
        "--push",
        type=float,
        metavar="P",
        help=f"the forces also hold pushes of P M g at the COM along the six world axes (with --mu; "
        f"default {d.DEFAULT_PUSH:g}, 0: none, at most {d.PUSH[1]:g})",
    )
    p.add_argument(
        "--push-floor",
        type=float,
        metavar="D",
        help=f"under each push every contact keeps f_n >= D M g / n, none at rest (with --mu; "
        f"default {d.DEFAULT_PUSH_FLOOR:g}, at most {d.PUSH_FLOOR[1]:g})",
    )
    p.add_argument(
        "--response",
        choices=d.RESPONSES,
        help="how the forces answer a push: weighted by the hand's stiffness (default "
        f"{d.DEFAULT_RESPONSE_HAND} with --hand) or the minimum-norm change (default "
        f"{d.DEFAULT_RESPONSE_POINTS} without)",
    )
    p.add_argument(
        "--torque-limits",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="with a hand and --mu: keep the joint torques within the hand's limits in the posture "
        "search (default on)",
    )
    p.add_argument(
        "--hand",
        metavar="NAME|none",
        help=f"hand to realize the grasp, e.g. allegro_right (default {d.DEFAULT_HAND}; see "
        "'handpose hands')",
    )
    p.add_argument("--title", help="a name for the scene")
    _add_surface(p)


def _add_surface(p: argparse.ArgumentParser) -> None:
    from handpose import inputs as d

    p.add_argument(
        "--surface",
        choices=d.SURFACES,
        help=f"what the fingers touch: the object's real surface (mesh) or its convex hull "
        f"(hull, the paper's model, exact for convex objects; default {d.DEFAULT_SURFACE})",
    )


def _add_outputs(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="PATH|-", help="write the JSON result ('-' for stdout)")
    p.add_argument(
        "--html", metavar="PATH|-", help="write the 3-D scene as a self-contained HTML page ('-' for stdout)"
    )
    p.add_argument(
        "--plot",
        metavar="PATH.png|.pdf|.svg",
        help="write the posture map, format by the extension (needs matplotlib)",
    )
    p.add_argument("--quiet", action="store_true", help="print no summary")


def build_parser() -> argparse.ArgumentParser:
    """Return the CLI's argument parser."""
    from handpose import inputs as d
    from handpose._version import __version__

    parser = _Parser(
        prog="handpose",
        description="The object posture that minimizes grasp contact forces (Ito et al. 2009).",
    )
    parser.add_argument("--version", action="version", version=f"handpose {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    solve = sub.add_parser(
        "solve",
        help="optimal posture, forces (and hand) for a grasp",
        description="Optimal posture, contact forces and hand for a grasp.",
    )
    _add_inputs(solve)
    _add_outputs(solve)
    solve.add_argument(
        "--check",
        action="store_true",
        help="simulate the grasp in MuJoCo (the 'sim' extra); exit 3 if it falls",
    )

    checker = sub.add_parser(
        "check",
        help="solve, then simulate the grasp in MuJoCo: does it hold?",
        description="Solve, then simulate the grasp in MuJoCo (nominal and perturbed cases).",
    )
    _add_inputs(checker)
    _add_outputs(checker)

    planner = sub.add_parser(
        "plan",
        help="choose the grasp: contacts, posture and hand configuration from the mesh alone",
        description="Sample contact sets on the object, rank them by the friction optimum, keep what the "
        "hand can hold; the best first.",
    )
    _add_inputs(planner, contacts=False)
    planner.add_argument(
        "--top", type=int, default=None, metavar="K", help=f"grasps to return (default {d.DEFAULT_TOP})"
    )
    planner.add_argument(
        "--candidates",
        type=int,
        default=None,
        metavar="N",
        help=f"contact sets to sample, at most {d.CANDIDATES[1]} (default {d.DEFAULT_CANDIDATES}, "
        f"{d.HAND_CANDIDATES} with a hand)",
    )
    planner.add_argument(
        "--seed", type=int, default=None, metavar="N", help=f"the sampler's seed (default {d.DEFAULT_SEED})"
    )
    planner.add_argument(
        "--check", action="store_true", help="simulate the top grasps in MuJoCo; drop those that fall"
    )
    planner.add_argument("--json", metavar="PATH|-", help="write the JSON plan ('-' for stdout)")
    planner.add_argument(
        "--html", metavar="PATH|-", help="write one page with the top grasps ('-' for stdout)"
    )
    planner.add_argument("--quiet", action="store_true", help="print no summary")

    batch = sub.add_parser(
        "batch",
        help="plan a folder (or CSV list) of objects on Dask into one Parquet table, resumably",
        description="Plan every object of INPUT (a folder of meshes, recursively, or a CSV list with a "
        "'path' column and optional scale, mass, density) on a Dask cluster; one Parquet part per "
        "object beside OUT, then the whole table in OUT.",
    )
    batch.add_argument("input", metavar="INPUT", help="a folder of meshes or a CSV list of objects")
    batch.add_argument("--out", required=True, metavar="RESULTS.parquet", help="the results table")
    batch.add_argument("--scale", type=float, metavar="S", help="mesh units -> metres for every object")
    batch_mass = batch.add_mutually_exclusive_group()
    batch_mass.add_argument("--mass", type=float, metavar="KG", help="every object's mass [kg]")
    batch_mass.add_argument("--density", type=float, metavar="KG_M3", help="every object's density [kg/m^3]")
    batch.add_argument(
        "--hand", metavar="NAME|none", help=f"hand to realize the grasps (default {d.DEFAULT_HAND})"
    )
    batch.add_argument("--mu", metavar="MU", help=f"friction coefficient (default {d.DEFAULT_MU:g})")
    batch.add_argument(
        "--margin", type=float, metavar="S", help=f"friction safety factor (default {d.DEFAULT_MARGIN:g})"
    )
    batch.add_argument(
        "--min-normal",
        type=float,
        metavar="FN",
        help=f"squeeze [N] (default {d.DEFAULT_MIN_NORMAL_WEIGHTS:g} M g)",
    )
    batch.add_argument(
        "--push", type=float, metavar="P", help=f"pushes to hold [Mg] (default {d.DEFAULT_PUSH:g})"
    )
    batch.add_argument(
        "--response",
        choices=d.RESPONSES,
        help=f"response to a push (default {d.DEFAULT_RESPONSE_HAND} with a hand, "
        f"{d.DEFAULT_RESPONSE_POINTS} without)",
    )
    batch.add_argument(
        "--gravity", type=float, metavar="G", help=f"gravity [m/s^2] (default {d.DEFAULT_GRAVITY:g})"
    )
    batch.add_argument(
        "--torque-limits",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="with a hand: keep the joint torques within the hand's limits (default "
        f"{'on' if d.DEFAULT_TORQUE_LIMITS else 'off'})",
    )
    batch.add_argument(
        "--top", type=int, default=None, metavar="K", help=f"grasps per object (default {d.DEFAULT_TOP})"
    )
    batch.add_argument(
        "--candidates",
        type=int,
        default=None,
        metavar="N",
        help=f"contact sets per object (default {d.DEFAULT_CANDIDATES}, {d.HAND_CANDIDATES} with a hand)",
    )
    batch.add_argument(
        "--seed",
        type=int,
        default=d.DEFAULT_SEED,
        metavar="N",
        help=f"the run's seed (default {d.DEFAULT_SEED})",
    )
    batch.add_argument("--check", action="store_true", help="simulate each object's grasps in MuJoCo")
    _add_surface(batch)
    batch.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local worker processes (default: one per core; 0: one object after the other, without Dask)",
    )
    batch.add_argument(
        "--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786"
    )
    again = batch.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="skip objects already done (the default)")
    again.add_argument(
        "--force", action="store_true", help="replan every object (also under settings other than OUT's)"
    )
    batch.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help=f"per object (default {d.DEFAULT_TIMEOUT:g})",
    )
    batch.add_argument("--quiet", action="store_true", help="print no progress and summary")

    view = sub.add_parser(
        "view",
        help="show the solved scene in a live 3-D viewer (127.0.0.1)",
        description="Solve, then serve the 3-D scene on 127.0.0.1 until Ctrl-C.",
    )
    _add_inputs(view)
    sub.add_parser("objects", help="list the shipped objects", description="List the shipped objects.")
    sub.add_parser("hands", help="list the hand models", description="List the hand models in robots/.")
    return parser


def _scene_from_args(args: argparse.Namespace) -> Any:
    from handpose.inputs import parse_mu, parse_points, parse_posture
    from handpose.io.scene import Scene, load_scene

    scene = load_scene(args.scene) if args.scene else Scene()
    raw_contacts, raw_posture = getattr(args, "contacts", None), getattr(args, "posture", None)
    contacts = parse_points(raw_contacts, "--contacts") if raw_contacts is not None else None
    posture = parse_posture(raw_posture) if raw_posture is not None else None
    mu = parse_mu(args.mu) if args.mu is not None else None
    return scene.override(
        object=args.object,
        scale=args.scale,
        mass=args.mass,
        density=args.density,
        contacts=contacts,
        posture=posture,
        gravity=args.gravity,
        method=getattr(args, "method", None),
        mu=mu,
        margin=args.margin,
        min_normal=args.min_normal,
        push=args.push,
        push_floor=args.push_floor,
        response=args.response,
        torque_limits=args.torque_limits,
        hand=args.hand,
        title=args.title,
        surface=args.surface,
    )


def _check_outputs(args: argparse.Namespace) -> None:
    """Fail early, before solving, when an output cannot be written."""
    from handpose.exceptions import InputError

    to_stdout = [flag for flag in ("json", "html", "plot") if getattr(args, flag, None) == "-"]
    if len(to_stdout) > 1:
        raise InputError(f"only one output can go to stdout ('-'), got --{' and --'.join(to_stdout)}")
    if args.plot and args.plot != "-" and Path(args.plot).suffix.lower() not in PLOT_FORMATS:
        raise InputError(
            f"--plot writes {', '.join(PLOT_FORMATS)} by the file's extension, got '{args.plot}'"
        )
    if args.plot == "-":
        raise InputError("--plot needs a file name: its extension gives the format")
    _require_outputs(args)
    for path, what in ((args.json, "the JSON"), (args.html, "the page"), (args.plot, "the plot")):
        _check_output(path, what)


def _require_outputs(args: argparse.Namespace) -> None:
    """Fail before solving when an output's optional module is missing (one line, exit 2)."""
    from handpose._util import require_module

    if getattr(args, "plot", None):
        require_module("matplotlib", "--plot", "plot")
    if getattr(args, "html", None):
        require_module("meshcat", "--html", None)


def _check_output(path: str | None, what: str) -> None:
    from handpose.exceptions import OutputError

    if path is None or path == "-":
        return
    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise OutputError(f"cannot write {what} '{p}': it is a directory")
    if p.exists() and not p.is_file():
        return  # a device or a pipe: written in place
    if not folder.is_dir():
        raise OutputError(f"cannot write {what} '{p}': directory '{folder}' does not exist")
    if not os.access(folder, os.W_OK):
        raise OutputError(f"cannot write {what} '{p}': directory '{folder}' is not writable")


def _cmd_solve(args: argparse.Namespace) -> int:
    from handpose.pipeline import check, solve

    _check_outputs(args)
    if args.check:
        _require_sim()
    sol = solve(_scene_from_args(args))
    if args.check and sol.realized:
        from handpose.geometry.decomposition import reporting

        bar = None if args.quiet else progress_bar(after=0.0)
        try:  # a line while CoACD decomposes the object (not for a cached one)
            with reporting(None if bar is None else decomposition_line(bar, sol.object.name)):
                sol = check(sol)
        finally:
            if bar is not None:
                bar.close()
    return _write_outputs(sol, args)


def _cmd_plan(args: argparse.Namespace) -> int:
    from handpose._io import write_atomic
    from handpose.io.report import plan_json, plan_summary
    from handpose.planning.planner import plan

    args.plot = None
    _check_outputs(args)
    if args.check:
        _require_sim()
    from handpose.geometry.decomposition import reporting

    progress = None if args.quiet else progress_bar(unit="")
    scene = _scene_from_args(args)
    line = None if progress is None else decomposition_line(progress, Path(str(scene.object)).stem)
    try:
        with reporting(line):  # the check's decomposition: a line in place of the bar
            result = plan(
                scene,
                top=args.top,  # None: the plan's defaults (inputs.py), as the Python API
                candidates=args.candidates,
                seed=args.seed,
                check=args.check,
                progress=progress,
            )
    finally:  # an error or Ctrl-C: its message is not written after a half-drawn bar
        if progress is not None:
            progress.close()
    extra = []
    if args.json and args.json != "-":
        write_atomic(args.json, plan_json(result))
        extra.append(f"json      {args.json}")
    if args.html and result.grasps:
        from handpose.io.viewer import export_plan_html, plan_html

        if args.html == "-":
            sys.stdout.write(plan_html(result))
        else:
            export_plan_html(result, args.html)
            extra.append(f"page      {args.html} (top {len(result.grasps)} grasps)")
    elif args.html:  # a page of no grasp shows nothing: say so rather than leave the user guessing
        where = "stdout" if args.html == "-" else f"'{args.html}'"
        from handpose.exceptions import HandposeWarning

        text = f"no page written to {where}: the plan holds no grasp to show"
        warnings.warn(text, HandposeWarning, stacklevel=1)
    return _finish(args, lambda: plan_json(result), lambda: plan_summary(result), extra, result)


class ProgressBar:
    """The progress bar of ``plan`` and ``batch``: a tqdm bar on a terminal's stderr.

    Use :func:`progress_bar`, which gives one only when the stream is a terminal (never in a
    pipe, a file, CI's log or a test's captured output). The plan's stages name the bar
    (``screen``, ``exact``, ``hand``, ...); a batch's bar counts objects. Nothing is shown
    before ``after`` seconds, so a short run prints nothing.

    Args:
        stream: the terminal to draw on.
        unit: what is counted, for the rate.
        after: [s] from the bar's creation before it is first drawn.
        leave: keep the finished bar on the screen (a batch) or clear it (a plan).
        rate: show the rate and the time left (a batch's objects; a plan's stages alternate,
            so it shows the time so far only).
    """

    def __init__(
        self,
        stream: Any,
        unit: str = "it",
        after: float = PROGRESS_AFTER,
        leave: bool = False,
        rate: bool = False,
    ):
        import time

        self.stream, self.unit, self.leave = stream, unit, leave
        self.format = None if rate else "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}]"
        self.shown_at = time.perf_counter() + after
        self.bar: Any = None
        self.stage = ""

    def __call__(self, stage: str, done: int, total: int) -> None:
        """The plan's callback: ``stage`` ``done`` of ``total``; stage ``"done"`` ends the bar."""
        import time

        if stage == "done" or self.stage == _STATUS:  # a status line gives way to the next stage's bar
            self.close()
            if stage == "done":
                return
        if self.bar is None:
            if time.perf_counter() < self.shown_at:
                return
            from tqdm import tqdm

            self.bar = tqdm(
                total=total,
                initial=done,
                desc=stage,
                bar_format=self.format,
                file=self.stream,
                unit=self.unit,
                leave=self.leave,
                dynamic_ncols=True,
                mininterval=0.1,
            )
            self.stage = stage
        elif stage != self.stage or total != self.bar.total:  # a new stage, counted from its own total
            self.bar.set_description_str(stage, refresh=False)
            self.bar.total, self.bar.n, self.stage = total, done, stage
            self.bar.refresh()
        else:
            self.bar.update(done - self.bar.n)

    def objects(self, done: int, total: int, seconds: float) -> None:
        """The batch's callback: ``done`` of ``total`` objects after ``seconds``."""
        self("objects", done, total)
        if done >= total:
            self.close()

    def write(self, text: str) -> None:
        """A line of text above the bar."""
        if self.bar is None:
            self.stream.write(text + "\n")
            self.stream.flush()
        else:
            self.bar.write(text, file=self.stream)

    def status(self, text: str) -> None:
        """A line of text in place of the bar, redrawn in place (a step with no count).

        Drawn at once (not after the bar's delay); the next stage's count replaces it.
        """
        if self.stage != _STATUS:
            self.close()
            from tqdm import tqdm

            self.bar = tqdm(
                desc=text,
                bar_format="{desc}",
                file=self.stream,
                leave=False,
                dynamic_ncols=True,
                mininterval=0.0,
            )
            self.stage = _STATUS
        else:
            self.bar.set_description_str(text)

    def close(self) -> None:
        """End the bar (cleared from the screen unless ``leave``)."""
        bar, self.bar, self.stage = self.bar, None, ""
        if bar is not None:
            bar.close()


_STATUS = "\0status"  # ProgressBar.stage while it shows a line of text


def decomposition_line(bar: ProgressBar, name: str) -> Any:
    """The callback of :func:`handpose.geometry.decomposition.reporting`: a live line on ``bar``.

    ``decomposing mug (864 faces) with CoACD: 12 s, cutting: pass 3, 4 of 8 parts begun``;
    cleared when the decomposition ends.
    """

    def show(p: Any) -> None:
        if p.step == "done":
            bar.close()
            return
        text = f"decomposing {name} ({p.faces} faces) with CoACD: {p.seconds:.0f} s"
        if p.step == "remeshing":
            text += ", remeshing it first"
        elif p.step == "cutting" and p.cut is not None:
            text += f", cutting: pass {p.cut + 1}, {p.begun} of {p.parts} parts begun"
            if p.triangles is not None and p.triangles != p.faces:
                text += f" (remeshed: {p.triangles} faces)"
        elif p.step == "merging":
            text += ", merging the pieces"
        bar.status(text)

    return show


def progress_bar(stream: Any = None, **options: Any) -> ProgressBar | None:
    """A :class:`ProgressBar` on ``stream`` (default stderr) when it is a terminal, else None."""
    stream = sys.stderr if stream is None else stream
    try:
        terminal = stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        terminal = False
    return ProgressBar(stream, **options) if terminal else None


def _cmd_batch(args: argparse.Namespace) -> int:
    from handpose.exceptions import InputError
    from handpose.inputs import DEFAULT_GRAVITY, DEFAULT_SURFACE, DEFAULT_TOP, DEFAULT_TORQUE_LIMITS, parse_mu
    from handpose.planning.batch import (
        DEFAULT_TIMEOUT,
        Settings,
        check_out,
        read_input,
        run_batch,
    )

    # every run-wide value is checked before any work (a bad one in a CSV row is its row's error)
    if args.workers is not None and args.workers < 0:
        raise InputError(f"--workers must be 0 or more, got {args.workers}")
    settings = Settings(
        hand=args.hand or "none",
        mu=None if args.mu is None else parse_mu(args.mu),
        margin=args.margin,
        min_normal=args.min_normal,
        push=args.push,
        response=args.response,
        torque_limits=DEFAULT_TORQUE_LIMITS if args.torque_limits is None else args.torque_limits,
        gravity=DEFAULT_GRAVITY if args.gravity is None else args.gravity,
        top=DEFAULT_TOP if args.top is None else args.top,
        candidates=args.candidates,
        seed=args.seed,
        check=args.check,
        surface=DEFAULT_SURFACE if args.surface is None else args.surface,
        timeout=DEFAULT_TIMEOUT if args.timeout is None else args.timeout,
    ).checked()
    _check_output(args.out, "the table")
    jobs = read_input(args.input, scale=args.scale, mass=args.mass, density=args.density)
    check_out(args.out, jobs, args.input)
    show = not args.quiet
    bar = progress_bar(unit="object", after=0.0, leave=True, rate=True) if show else None

    def announce(link: str) -> None:
        if bar is not None:
            bar.write(f"dask dashboard: {link}")
        elif show:
            sys.stderr.write(f"dask dashboard: {link}\n")

    try:
        summary = run_batch(
            jobs,
            settings,
            args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            force=args.force,
            progress=None if bar is None else bar.objects,
            announce=announce,
        )
    finally:
        if bar is not None:
            bar.close()
    if show:
        sys.stdout.write(summary.text() + f"\ntable     {args.out}\n")
    return EXIT_OK


def _cmd_check(args: argparse.Namespace) -> int:
    args.check = True
    return _cmd_solve(args)


def _require_sim() -> None:
    """Fail before solving when MuJoCo is missing (nothing gets written)."""
    import importlib.util

    from handpose.exceptions import InputError

    if importlib.util.find_spec("mujoco") is None:
        raise InputError(
            "the physics check needs MuJoCo, which is not installed: pip install 'handpose[sim]'"
        )


def _write_outputs(sol: Any, args: argparse.Namespace) -> int:
    """Write the JSON first (a later output failing must not lose it), then the page and plot."""
    from handpose._io import write_atomic
    from handpose.io.report import summary, to_json

    extra = []
    if args.json and args.json != "-":
        write_atomic(args.json, to_json(sol))
        extra.append(f"json      {args.json}")
    if args.html:
        from handpose.io.viewer import export_html, scene_html

        if args.html == "-":
            page, info = scene_html(sol)
            sys.stdout.write(page)
        else:
            info = export_html(sol, args.html)
            extra.append(f"page      {args.html} (force arrows: 1 N = {info.force_scale * 1000:.3g} mm)")
    if args.plot:
        from handpose.io.plot import plot_posture_map

        plot_posture_map(sol, args.plot)
        extra.append(f"plot      {args.plot}")
    return _finish(args, lambda: to_json(sol), lambda: summary(sol), extra, sol)


def _finish(
    args: argparse.Namespace, json_text: Any, summary_text: Any, extra: list[str], result: Any
) -> int:
    """Print the JSON or the summary (with the written outputs); exit 3 when not realized."""
    if args.json == "-":
        sys.stdout.write(json_text())
    elif not args.quiet and args.html != "-":
        sys.stdout.write(summary_text() + "".join(line + "\n" for line in extra))
    if not result.realized:
        sys.stderr.write(f"error: not realized: {result.reason}\n")
        return EXIT_UNREALIZED
    return EXIT_OK


def _cmd_view(args: argparse.Namespace) -> int:
    from handpose._util import require_module
    from handpose.io.report import summary
    from handpose.io.viewer import serve
    from handpose.pipeline import solve

    require_module("meshcat", "handpose view", None)

    sol = solve(_scene_from_args(args))
    sys.stdout.write(summary(sol))
    sys.stdout.flush()
    serve(sol)
    # meshcat's zmq context and its exit hooks can hang the interpreter's teardown once the
    # server is gone; everything is written and stopped, so leave at once
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(EXIT_OK)


def _cmd_objects(args: argparse.Namespace) -> int:
    from handpose._io import read_toml
    from handpose._resources import data_dir
    from handpose.geometry.objects import shipped_objects

    for name in shipped_objects():
        desc = read_toml(data_dir("objects") / f"{name}.toml")
        print(f"{name:<10} {desc.get('description', '')}")
    return EXIT_OK


def _cmd_hands(args: argparse.Namespace) -> int:
    from handpose.hand.model import load_hand_spec, shipped_hands

    for name in shipped_hands():
        spec = load_hand_spec(name)
        fingers = ", ".join(f"{k}={f.frame}" for k, f in spec.fingers.items())
        print(f"{name:<14} {spec.description}")
        print(f"{'':<14} fingertips {fingers}; tip radius {spec.tip_radius * 1000:g} mm")
    return EXIT_OK


def _show_warning(
    message: Any, category: Any, filename: str, lineno: int, file: Any = None, line: str | None = None
) -> None:
    """Print handpose's own warnings as one line; libraries' deprecation notes are dropped."""
    from handpose.exceptions import HandposeWarning

    if issubclass(category, HandposeWarning):
        sys.stderr.write(f"warning: {message}\n")


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; return the exit code."""
    from handpose.exceptions import HandposeError

    parser = build_parser()
    args = parser.parse_args(_join_signed_values(list(sys.argv[1:] if argv is None else argv)))
    if args.command is None:
        sys.stderr.write(
            "error: no command given; use one of solve, check, plan, batch, view, objects, hands "
            "(see 'handpose --help')\n"
        )
        return EXIT_INPUT
    commands = {
        "solve": _cmd_solve,
        "check": _cmd_check,
        "plan": _cmd_plan,
        "batch": _cmd_batch,
        "view": _cmd_view,
        "objects": _cmd_objects,
        "hands": _cmd_hands,
    }
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = _show_warning
        try:
            return commands[args.command](args)
        except HandposeError as err:
            text = " ".join(str(err).split())
            sys.stderr.write(f"error: {text}\n")
            return err.exit_code
        except KeyboardInterrupt:
            sys.stderr.write("error: interrupted\n")
            return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
