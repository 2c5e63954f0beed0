"""The command line: ``hubopt footprint`` (contact demo), more stages as they land."""
from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
from pathlib import Path

from .errors import InputError, SolveError
from .params import ProcessParams

log = logging.getLogger("hubopt")


def _params(path: str | None) -> ProcessParams:
    return ProcessParams() if path is None else ProcessParams.from_toml(path)


def _publish(tmp: Path, out: Path) -> None:
    """Move finished files from ``tmp`` into ``out``, so that a failed run leaves nothing half-written."""
    out.mkdir(parents=True, exist_ok=True)
    for f in tmp.iterdir():
        f.replace(out / f.name)


def cmd_footprint(args: argparse.Namespace) -> None:
    """Contact patch, footprint and one-pass depth on a plane for the given (or the paper's) parameters."""
    from .contact import DiscGrid, Plane, plane_frames, solve_contact
    from .plot import plot_contact
    from .removal import footprint
    import numpy as np

    params = _params(args.config)
    out = Path(args.out)
    plane = Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    summary = {"params": params.to_dict(), "feed_mm_s": args.feed, "forces": {}}
    with tempfile.TemporaryDirectory(dir=out.parent if out.parent.exists() else None) as tmpname:
        tmp = Path(tmpname)
        for F in args.force:
            c = solve_contact(plane_frames(params), plane, params, DiscGrid(), force_n=F)
            fp = footprint(c, params, spacing_mm=0.1)
            length, width = fp.extent()
            prof = fp.pass_profile(args.feed)
            summary["forces"][f"{F:g}N"] = {"h_mm": c.h_mm, "patch_length_mm": length, "patch_width_mm": width,
                                             "peak_pressure_mpa": float(c.pressure_mpa.max()),
                                             "peak_depth_um_per_pass": float(prof.max())}
            fig = plot_contact(c, fp, args.feed, title=f"plane, F = {F:g} N")
            fig.savefig(tmp / f"footprint_{F:g}N.png", dpi=110)
            log.info("F = %g N: h = %.4f mm, patch %.1f x %.1f mm, peak depth %.1f um per pass at %g mm/s",
                     F, c.h_mm, width, length, prof.max(), args.feed)
        (tmp / "footprint.json").write_text(json.dumps(summary, indent=2))
        _publish(tmp, out)
    print(json.dumps(summary["forces"], indent=2))
    print(f"wrote {out}/footprint.json and footprint_*.png")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hubopt", description=__doc__)
    ap.add_argument("--quiet", action="store_true", help="only errors")
    sub = ap.add_subparsers(dest="command", required=True)
    fp = sub.add_parser("footprint", help="contact patch and footprint on a plane (the contact demo)")
    fp.add_argument("--config", help="TOML file with a [process] table")
    fp.add_argument("--force", type=float, nargs="+", default=[8.0, 12.0], help="normal forces [N]")
    fp.add_argument("--feed", type=float, default=10.0, help="feed of the one-pass profile [mm/s]")
    fp.add_argument("--out", default="out", help="output folder")
    fp.set_defaults(func=cmd_footprint)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.ERROR if args.quiet else logging.INFO, format="%(message)s")
    try:
        args.func(args)
    except (InputError, SolveError, ValueError) as exc:
        print(f"hubopt: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
