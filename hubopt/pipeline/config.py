"""The configuration of a plan: the tables [process], [moves], [tool], [face], [plan], [verify] and [cell] of a TOML
file, every field with its unit, meaning and valid range."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..cell.robots import CellParams
from ..errors import InputError
from ..geometry.face import FaceRule
from ..geometry.segmentation import Arcs, Lines, SweepFamily
from ..measure.scan import MeasureParams
from ..model.tool import ToolShape
from ..params import MoveParams, ProcessParams, _TomlMixin, choice, read_toml, spec
from ..planning.sequencing import METHODS
from ..verify.verifier import Resolution

SPACING_METHODS = ("greedy", "paper_greedy", "global")


@dataclass(frozen=True)
class PlanConfig(_TomlMixin):
    """How the pipeline plans (the ``[plan]`` table of a config file)."""

    TABLE = "plan"

    sweep: str = choice("arcs", ("arcs", "lines"), "sweep family of the segmentation")
    sweep_angle_deg: float = spec(90.0, "deg", "direction of straight sweeps (lines only)", lo=-360.0, hi=360.0)
    r_mm: float = spec(1.0, "mm", "sweep spacing r of the segmentation", lo=0.1, hi=20.0, lo_open=False, hi_open=False)
    spacing: str = choice("global", SPACING_METHODS, "spacing planner: global (every pass of an open sub-region "
                          "in one NLP, started from the greedy and never worse than it), exact-gradient greedy, or "
                          "the paper's derivative-free greedy")
    pass_gap_mm: float = spec(20.0, "mm", "nominal gap between passes: sets each sub-region's number of passes",
                              lo=0.0, hi=500.0, hi_open=False)
    gap_min_mm: float = spec(2.0, "mm", "smallest gap between passes", lo=0.0, hi=500.0, hi_open=False)
    gap_max_mm: float = spec(30.0, "mm", "largest gap between passes", lo=0.0, hi=500.0, hi_open=False)
    station_mm: float = spec(8.0, "mm", "spacing of the planning stations along the passes", lo=1.0, hi=100.0,
                             lo_open=False, hi_open=False)
    row_mm: float = spec(2.0, "mm", "spacing of the planning rows across the passes", lo=0.2, hi=20.0, lo_open=False,
                         hi_open=False)
    sequencing: str = choice("auto", METHODS, "sequencing method")
    over_weight: float = spec(10.0, "1", "penalty on over-grind in the spacing NLPs: um of MR per um over (a "
                              "neighbour's footprint can leave a sub-region's border above the limit before it "
                              "is planned, so the limit cannot be hard there)", lo=0.0)
    depth_weight: float = spec(0.0, "1", "pull of the spacing NLPs towards the aimed depth from above: um of MR "
                               "per um of mean depth", lo=0.0, lo_open=False)
    profile_station_mm: float = spec(8.0, "mm", "spacing along an open sub-region's passes of the stations at "
                                     "which its cross profiles are measured on the face", lo=1.0, hi=100.0,
                                     lo_open=False, hi_open=False)
    profile_step_mm: float = spec(4.0, "mm", "spacing of the levels at which each sub-region's cross profiles are "
                                  "measured on the face", lo=0.5, hi=50.0, lo_open=False, hi_open=False)
    fit_weight: float = spec(0.05, "1/um", "pull of the spacing NLPs towards an even depth: um of MR per um^2 of "
                             "mean squared deviation from the aimed depth", lo=0.0, lo_open=False)
    aim_um: float = spec(5.0, "um", "the spacing NLPs aim this far above the wanted depth (inside the tolerance "
                         "band, so that what the model misses stays in it)", lo=0.0, lo_open=False)
    cover_mr_um: float = spec(0.5, "um", "the greedy adds passes to a sub-region until its MR is at most this",
                              lo=0.0, lo_open=False)
    max_facet_deg: float = spec(2.0, "deg", "median angle between neighbouring facets of the face (creases over 30 "
                                "deg not counted) above which the mesh counts as coarse: faceted normals and "
                                "facets make the contact model jump", lo=0.0)
    coarse: str = choice("smooth", ("smooth", "refuse"), "a coarse face mesh (a CAD export's faceting): smooth it by "
                         "Loop subdivision until its facets meet max_facet_deg, or refuse it")
    min_cell_mm2: float = spec(50.0, "mm^2", "sub-regions smaller than this get no passes (their neighbours' "
                               "footprints cover them)", lo=0.0, lo_open=False)
    level_search: str = choice("closed", ("closed", "polish", "off"), "pass levels of a closed (ring) "
                               "sub-region: chosen by discrete search over its cross profiles "
                               "(hubopt.planning.levels) and kept in every mode (the global NLP then plans the open "
                               "sub-regions only); 'polish': searched, then moved by the global NLP when spacing = "
                               "global; or 'off': by the spacing planner")
    level_grid_mm: float = spec(2.0, "mm", "spacing of the candidate levels of the level search", lo=0.1, hi=20.0,
                                lo_open=False, hi_open=False)
    refine: str = choice("face", ("face", "off"), "feed refinement: plan the feed of every contact waypoint of "
                         "the built trajectory again for an even depth over the whole face "
                         "(hubopt.motion.refine), or off")
    refine_spacing_mm: float = spec(2.0, "mm", "spacing of the face points of the feed refinement", lo=0.5, hi=20.0,
                                    lo_open=False, hi_open=False)
    refine_step_mm: float = spec(1.5, "mm", "pose step along the trajectory of the feed refinement's model (1.5: "
                                 "one pose per 1 mm move)", lo=0.2, hi=20.0, lo_open=False, hi_open=False)
    refine_time_weight: float = spec(0.01, "um^2/s", "weight of the grinding time in the feed refinement, against "
                                     "the mean squared depth error", lo=0.0, lo_open=False)
    refine_knot_mm: float = spec(3.0, "mm", "the feed refinement plans the feed at contact waypoints this far "
                                 "apart (the nearest whole number of path steps; v^2 linear between)", lo=0.0,
                                 hi=200.0, hi_open=False)
    refine_over_weight: float = spec(100.0, "1", "weight of the squared depth above wanted + over-grind - "
                                     "refine_over_margin_um in the feed refinement, against the mean squared "
                                     "error (0: the mean square alone)", lo=0.0, lo_open=False)
    refine_over_margin_um: float = spec(2.5, "um", "the feed refinement holds the depth this far under wanted + "
                                        "over-grind, for what its model does not resolve (h at landings, the "
                                        "depth between its points): about the RMS of the planner's depth against "
                                        "the verifier's (results/verify.json); the verify-and-tighten rounds hold "
                                        "the rest", lo=0.0, lo_open=False)
    refine_max_iter: int = spec(1500, "1", "Ipopt's iteration cap for each solve of the feed refinement (its "
                                "monotone barrier starts from the spacing stage's feed; a plan far from it, many "
                                "sub-regions of cross passes say, may need more)", lo=10, hi=100000,
                                lo_open=False, hi_open=False)
    wear_rounds: int = spec(2, "1", "with paper wear ([process] wear_per_s > 0): the feed refinement is solved again "
                            "this many times, each with the wear clock of the feed the previous solve refined (the "
                            "first uses the spacing stage's feed); 0: once", lo=0, hi=10, lo_open=False,
                            hi_open=False)
    tighten_rounds: int = spec(3, "1", "with tighten = 'solve': verify-and-tighten rounds after the feed "
                               "refinement: the verifier (on its "
                               "own points, of another seed than the final verification's, and on points along the "
                               "face's edges and creases, where the depth peaks) finds where the depth "
                               "exceeds wanted + over-grind - verify_guard_um, the refinement lowers its limit at "
                               "its own points there by the excess and solves again (0: none)", lo=0, hi=20,
                               lo_open=False, hi_open=False)
    tighten: str = choice("solve", ("solve", "mend"), "what the verified excess after the feed refinement is met "
                          "with: 'mend', only the moves that grind the points past the limit sped up "
                          "(mend_rounds times), or 'solve', the refinement solved again with its limits lowered "
                          "there (tighten_rounds times), its last solve then mended")
    mend_rounds: int = spec(2, "1", "verify-and-mend rounds after the last tighten round's solve, which no round "
                            "verified (with tighten = 'mend', after the feed refinement): where the verifier "
                            "finds the depth past wanted + over-grind - verify_guard_um, the limit is lowered as "
                            "in a tighten round and the feed is only sped up, at the moves that grind the points "
                            "past it, so no other point is ground deeper (0: none)", lo=0, hi=20, lo_open=False,
                            hi_open=False)
    verify_guard_um: float = spec(1.4, "um", "the rounds hold the verified depth this far under wanted + "
                                  "over-grind: at least twice the RMS change of the verifier's depth when its "
                                  "resolution is halved (benchmarks/verify.py --converge)", lo=0.0, lo_open=False,
                                  hi=20.0)
    sim_spacing_mm: float = spec(1.0, "mm", "spacing of the simulation's point cloud on the face", lo=0.25, hi=20.0,
                                 lo_open=False, hi_open=False)
    sim_step_mm: float = spec(0.5, "mm", "pose step of the simulated trajectory", lo=0.05, hi=20.0, lo_open=False,
                              hi_open=False)
    seed: int = spec(0, "1", "seed of every random choice", lo=0, lo_open=False)
    min_within: float = spec(0.85, "1", "quality gate: the least verified share of the reachable face within "
                             "tolerance; below it, or with any verified point over the limit or any collision, "
                             "hubopt plan warns and exits with status 3", lo=0.0, hi=1.0, lo_open=False,
                             hi_open=False)
    overrun: str = choice("footprint", ("footprint", "off"), "runs that leave the face across its edge with the "
                          "disc's body behind them (over the face) run on past the edge, over the void, by half the "
                          "footprint's length along the feed on a plane (from the contact model: 3.4 mm for the "
                          "default tool), so that the last mm before the edge are ground as those inside; off: runs "
                          "end at the edge")
    cross: str = choice("lines", ("off", "lines", "beside"), "cross passes: where the reachability map finds the "
                        "tool clear of the part at a point, but not feeding along the sweep family's curves, the "
                        "patches of such points are ground by straight passes in the feed direction (every 45 deg, "
                        "its sense setting the disc's side) that keeps the tool clear at most of them "
                        "(hubopt.pipeline.cross); beside: first by passes along the sweep curves with the disc "
                        "tilted beside them (to the side that keeps it clear), then by straight passes; or off")
    cross_tile_mm: float = spec(150.0, "mm", "cross patches are cut by the sweep's sub-regions and into squares of "
                                "this side, each with its own feed direction: the lines then run across a ring "
                                "within a square's turn of its radius, and each spacing NLP stays small", lo=20.0,
                                hi=5000.0, lo_open=False, hi_open=False)
    reach_spacing_mm: float = spec(4.0, "mm", "spacing of the face points at which the reachability map tests "
                                   "whether a clear tool pose touches them", lo=1.0, hi=50.0, lo_open=False,
                                   hi_open=False)

    def sweep_family(self) -> SweepFamily:
        """The sweep family: concentric arcs about the axis, or lines at ``sweep_angle_deg``."""
        return Arcs() if self.sweep == "arcs" else Lines(float(np.radians(self.sweep_angle_deg)))

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("seed", "wear_rounds", "tighten_rounds", "mend_rounds"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise InputError(f"PlanConfig.{name} = {v!r}: expected a whole number")
        if self.gap_min_mm > self.gap_max_mm:
            raise InputError(f"PlanConfig.gap_min_mm = {self.gap_min_mm} mm is above gap_max_mm = "
                             f"{self.gap_max_mm} mm")


_TABLES = {"process": ProcessParams, "moves": MoveParams, "tool": ToolShape, "face": FaceRule, "plan": PlanConfig,
           "verify": Resolution, "cell": CellParams, "measure": MeasureParams}


@dataclass(frozen=True)
class Config:
    """Everything a plan depends on: one table each in a TOML file ([process], [moves], [tool], [face], [plan],
    [verify], [cell]), and how its scans are read ([measure])."""

    process: ProcessParams = ProcessParams()
    moves: MoveParams = MoveParams()
    tool: ToolShape = ToolShape()
    face: FaceRule = FaceRule()
    plan: PlanConfig = PlanConfig()
    verify: Resolution = Resolution()
    cell: CellParams = CellParams()
    measure: MeasureParams = MeasureParams()

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Config":
        unknown = sorted(set(data) - set(_TABLES))
        if unknown:
            raise InputError(f"config: unknown table(s) {unknown}; valid tables are {sorted(_TABLES)}")
        parts = {}
        for name, kind in _TABLES.items():
            table = data.get(name, {})
            if not isinstance(table, dict):
                raise InputError(f"config: [{name}] must be a table of keys, not {table!r}")
            parts[name] = kind.from_dict(table)
        return cls(**parts)

    @classmethod
    def from_toml(cls, path: str | Path) -> "Config":
        return cls.from_dict(read_toml(path, "config file"))

    def to_dict(self) -> dict[str, Any]:
        return {name: dataclasses.asdict(getattr(self, name)) for name in _TABLES}

    def to_toml(self, path: str | Path) -> None:
        from ..params import to_toml_text
        Path(path).write_text("\n".join(to_toml_text(getattr(self, n), n) for n in _TABLES))
