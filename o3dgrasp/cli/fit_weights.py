"""``o3dgrasp fit-weights``: weights of the combined heatmap fitted to measured pressure."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ._lab import Loader, add_geometry_options, add_set_arguments, parse_sets, settings_from

HELP = "fit the combined-heatmap weights to measured pressure of several parts"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fit-weights",
        help=HELP,
        description=(
            "Find the weights of the combined heatmap H_c that maximise its mean Pearson "
            "correlation with the measured pressure over several measured parts, starting "
            "from the paper's og=1.8, ow=0.01, cog=1.5, s=0.5. A correlation ignores the "
            "scale of H_c, and on one view H_og and H_ow are the same map up to a factor, "
            "so og and ow are held and cog and s fitted (bounded, deterministic). Each set "
            "is also scored with weights fitted on the others (leave one part out), so an "
            "over-fit shows. The result is never worse than the start weights. See "
            "docs/lab.md."
        ),
        epilog=(
            "example: o3dgrasp fit-weights --set a.stl pad.toml a.csv "
            "--set b.stl pad.toml b.csv --out weights.json"
        ),
    )
    add_set_arguments(p)
    p.add_argument(
        "--start",
        metavar="og=..,ow=..,cog=..,s=..",
        help="start weights (default the paper's og=1.8,ow=0.01,cog=1.5,s=0.5)",
    )
    p.add_argument(
        "--fit",
        default="cog,s",
        metavar="cog,s",
        help="the weights to fit, of cog and s (default both; the others keep --start)",
    )
    p.add_argument(
        "--max-weight",
        type=float,
        default=10.0,
        metavar="W",
        help="upper bound of the fitted w_cog and w_s (default 10)",
    )
    p.add_argument("--out", "-o", metavar="FIT.json", help="write the fit as JSON (atomically)")
    p.add_argument(
        "--plot",
        metavar="FILE.png",
        help="the leave-one-part-out figure (default: the --out name with .png)",
    )
    add_geometry_options(p, weights=False)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from .. import _checks
    from .._files import Outputs
    from ..settings import Weights

    triples = parse_sets(args, "fit-weights")
    start = Weights.parse(args.start) if args.start else Weights()
    _checks.positive("--max-weight", args.max_weight)
    settings = settings_from(args, weights=start)
    with Outputs(inputs=[path for triple in triples for path in triple]) as outputs:
        out = outputs.file(args.out, "--out") if args.out else None
        plot = args.plot or (Path(args.out).with_suffix(".png") if args.out else None)
        plot = outputs.file(plot, "--plot") if plot else None
        if plot is not None:
            from ..figures import require_matplotlib

            require_matplotlib()
        fit = _fit(args, triples, start=start, settings=settings)
        # Everything is staged, then committed together: no partial output.
        if out is not None:
            from ..document import dumps

            outputs.stage(out, dumps(_document(fit, triples)).encode("utf-8"))
        if plot is not None:
            from ..figures import fit_png

            outputs.stage(plot, fit_png(fit))
        outputs.commit()
    if not args.quiet:
        _print(fit, args.view)
        for path in (out, plot):
            if path is not None:
                print(f"wrote {path}")
    return 0


def _fit(args: argparse.Namespace, triples, *, start, settings):
    """Reduce every set to its features and fit the weights."""
    from .. import lab

    # The measurement files first: a bad one fails in a moment, before any projection.
    loader = Loader(args, settings)
    measured = [lab.read_measurements(t[2], mm_per_unit=loader.mm_per_unit(t[0])) for t in triples]
    sets = [
        lab.fit_set(loader.result(part_path, gripper_path), m, view=args.view)
        for (part_path, gripper_path, _), m in zip(triples, measured, strict=True)
    ]
    names = [s.name for s in sets]
    if len(set(names)) != len(names):  # the same part and gripper measured twice
        sets = [
            type(s)(f"{s.name}#{i}", s.features, s.pressure) for i, s in enumerate(sets, start=1)
        ]
    return lab.fit_weights(
        sets,
        start=start,
        fit=[k.strip() for k in args.fit.split(",") if k.strip()],
        max_weight=args.max_weight,
    )


def _weights_text(w) -> str:
    return f"og={w.og:.6g},ow={w.ow:.6g},cog={w.cog:.6g},s={w.s:.6g}"


def _document(fit, triples) -> dict:
    from ..document import clean
    from ..results import TERMS

    return clean(
        {
            "objective": "mean Pearson r of H_c with the mean pressure over the sets",
            "fitted": list(fit.fitted),
            "held": [k for k in TERMS if k not in fit.fitted],
            "no_effect": list(fit.inert),
            "max_weight": fit.max_weight,
            "start": fit.start.as_dict(),
            "weights": fit.weights.as_dict(),
            "weights_option": _weights_text(fit.weights),
            "improved": fit.improved,
            "mean_r_start": fit.mean_r_start,
            "mean_r_fitted": fit.mean_r_fitted,
            "gain": fit.gain,
            "mean_r_left_out": fit.mean_r_left_out,
            "sets": [
                {
                    "name": name,
                    "part": t[0],
                    "gripper": t[1],
                    "measurements": t[2],
                    "r_start": fit.r_start[k],
                    "r_fitted": fit.r_fitted[k],
                    "r_left_out": fit.r_left_out[k],
                    **(
                        {"left_out_weights": fit.left_out_weights[k].as_dict()}
                        if fit.left_out_weights
                        else {}
                    ),
                }
                for k, (name, t) in enumerate(zip(fit.names, triples, strict=True))
            ],
        }
    )


def _print(fit, view: str) -> None:
    from ..results import TERMS

    print(f"{len(fit.names)} measurement set(s), view {view}; r = Pearson r of H_c with pressure")
    print(f"{'weights':<18} {'og':>6} {'ow':>6} {'cog':>7} {'s':>7}  {'mean r':>7}")
    for label, w, r in (
        ("start", fit.start, fit.mean_r_start),
        ("fitted", fit.weights, fit.mean_r_fitted),
    ):
        print(f"{label:<18} {w.og:6.3g} {w.ow:6.3g} {w.cog:7.3f} {w.s:7.3f}  {r:7.3f}")
    held = [k for k in TERMS if k not in fit.fitted]
    print(f"fitted: {', '.join(fit.fitted) or 'nothing'}; held at the start: {', '.join(held)}")
    if fit.inert:
        print(
            f"  ({', '.join(fit.inert)}: the map is the same at every measured point, "
            "so its weight cannot change a correlation)"
        )
    if fit.improved:
        print(f"gain over the start weights: {fit.gain:+.3f} mean r")
    else:
        print("no weights beat the start weights: keeping them")
    width = max(len(n) for n in fit.names)
    print(f"{'set':<{width}}  {'r start':>7}  {'r fitted':>8}  {'r left out':>10}")
    for k, name in enumerate(fit.names):
        left = fit.r_left_out[k]
        left_text = "n/a" if math.isnan(left) else f"{left:.3f}"
        print(f"{name:<{width}}  {fit.r_start[k]:7.3f}  {fit.r_fitted[k]:8.3f}  {left_text:>10}")
    if fit.left_out_weights:
        print(
            f"leave-one-part-out mean r: {fit.mean_r_left_out:.3f} "
            f"(start weights: {fit.mean_r_start:.3f}); a value well below the fitted "
            f"{fit.mean_r_fitted:.3f} means the fit does not carry over to new parts"
        )
    else:
        print("one set only: no leave-one-part-out check (measure more parts)")
    print(f"use: --weights {_weights_text(fit.weights)}")
