"""Interval-movement planning (paper section 3): the path type of every cell and the order of the cells,
so that the tool's moves between cells take the least time.

A cell's four path types (``passes.PATH_TYPES``) fix where its zig-zag starts and ends; ``ends`` holds them
as an array (n, 4, 2, 3) [mm]: cell, type, (start, end), xyz.  A :class:`MoveModel` prices a move from the
end of one cell to the start of the next [s]: lifted (up ``lift_mm`` at the landing speed, across at the
travel speed, down again) or, where the two points are neighbours on the face, in contact at the contact
feed.  The tool starts at ``MoveParams.start_mm`` in the air and ends at the last cell (an open path).

Methods (``sequence(..., method=...)``):

* ``exact``: dynamic programme over subsets with states (set, last cell, its type); proves the optimum;
  used by ``auto`` up to ``EXACT_MAX`` cells (16 cells: about 2 s);
* ``heuristic``: local search over the order (relocate, swap, reversal moves) with the best types for each
  order from an exact O(16 n) dynamic programme, from a greedy and from seeded random starts; ``auto``
  above ``EXACT_MAX`` cells;
* ``ga_tsp``: the paper's method: a genetic algorithm (pygad) over the types, each fitness the length of
  the best order for those types from python-tsp (exact DP up to 9 cells, 2-opt local search above);
* ``plain``: cells in index order, all of type 1 (the paper's case B).

The heuristic and GA+TSP results are never worse than the plain order (it is returned if they are).
"""
from __future__ import annotations

import functools
import logging
import random
import time
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from ..errors import InputError
from ..geometry.passes import ends_from_corners
from ..params import MoveParams

log = logging.getLogger(__name__)

Method = Literal["auto", "exact", "heuristic", "ga_tsp", "plain"]
METHODS = ("auto", "exact", "heuristic", "ga_tsp", "plain")
EXACT_MAX = 16
LOCAL_FULL_MAX = 40
"""Up to this many cells the heuristic's local search prices every relocate, swap and reversal, from the greedy
order and its random restarts; beyond it only moves within LOCAL_WINDOW places, from the greedy order."""
LOCAL_WINDOW = 12
LOCAL_MAX_STEPS = 100
LOCAL_WORK = 5e6


@dataclass(frozen=True)
class MoveModel:
    """Time [s] and length [mm] of the moves between cells.

    params : speeds, lift height and start position; contact : optional ``(a, b) -> bool`` that says when
    the tool may go from a to b without lifting (e.g. :func:`hubopt.geometry.passes.is_contact_move`);
    distance : optional ``(A (k, 3), B (k, 3)) -> (k,)`` [mm] in place of the Euclidean distance.
    """

    params: MoveParams = MoveParams()
    contact: Callable | None = None
    distance: Callable | None = None

    def _dist(self, A, B):
        A, B = np.atleast_2d(A), np.atleast_2d(B)
        return np.linalg.norm(B - A, axis=1) if self.distance is None else np.asarray(self.distance(A, B), float)

    def lifted(self, A, B) -> np.ndarray:
        """(k,) bool: whether each move lifts."""
        A, B = np.atleast_2d(A), np.atleast_2d(B)
        if self.contact is None:
            return np.ones(len(A), bool)
        return np.array([not self.contact(a, b) for a, b in zip(A, B)], bool)

    def length(self, A, B) -> np.ndarray:
        """Length of each move (k,) [mm]: up, across and down for a lifted move; straight for a contact move."""
        d = self._dist(A, B)
        return np.where(self.lifted(A, B), d + 2 * self.params.lift_mm, d)

    def time(self, A, B) -> np.ndarray:
        """Time of each move (k,) [s]."""
        p = self.params
        d = self._dist(A, B)
        up_down = 2 * p.lift_mm / p.landing_mm_s
        return np.where(self.lifted(A, B), up_down + d / p.travel_mm_s, d / p.contact_feed_mm_s)

    def from_start(self, B) -> tuple[np.ndarray, np.ndarray]:
        """(length [mm], time [s]) of the first moves from the start position in the air to each landing
        point B (k, 3): across above the point, then down."""
        p = self.params
        B = np.atleast_2d(B)
        above = B + np.array([0.0, 0.0, p.lift_mm])
        d = self._dist(np.tile(p.start_mm, (len(B), 1)), above)
        return d + p.lift_mm, d / p.travel_mm_s + p.lift_mm / p.landing_mm_s


@dataclass(frozen=True)
class Costs:
    """Move times: ``first`` (n, 4) from the start to each cell/type; ``between`` (n, 4, n, 4) [s]."""

    first: np.ndarray
    between: np.ndarray

    @property
    def n(self) -> int:
        return self.first.shape[0]

    def total(self, order, types) -> float:
        order, types = np.asarray(order, int), np.asarray(types, int) - 1
        if len(order) == 0:
            return 0.0
        c = self.first[order[0], types[order[0]]]
        c += self.between[order[:-1], types[order[:-1]], order[1:], types[order[1:]]].sum()
        return float(c)


def move_costs(ends: np.ndarray, model: MoveModel) -> Costs:
    """The cost tensors of a problem with cell ends (n, 4, 2, 3) [mm]."""
    ends = np.asarray(ends, float)
    if ends.ndim != 4 or ends.shape[1:] != (4, 2, 3):
        raise InputError(f"cell ends of shape {ends.shape}: expected (n, 4, 2, 3)")
    n = ends.shape[0]
    starts = ends[:, :, 0].reshape(-1, 3)
    finishes = ends[:, :, 1].reshape(-1, 3)
    first = model.from_start(starts)[1].reshape(n, 4) if n else np.zeros((0, 4))
    A = np.repeat(finishes, 4 * n, axis=0)
    B = np.tile(starts, (4 * n, 1))
    between = model.time(A, B).reshape(n, 4, n, 4) if n else np.zeros((0, 4, 0, 4))
    return Costs(first, between)


@dataclass(frozen=True)
class Move:
    """One move between cells (or from the start): from a to b [mm], its length [mm], time [s], lifted."""

    a: np.ndarray
    b: np.ndarray
    length_mm: float
    time_s: float
    lifted: bool


@dataclass(frozen=True)
class Sequence:
    """A sequencing result.

    order : (n,) int, cells in visiting order; types : (n,) int in 1..4, indexed by cell; moves : the n moves
    (from the start, then between consecutive cells); interval_mm / interval_s : their total length / time;
    lifts : lifted moves between cells (the first landing not counted); optimal : proved optimal (exact).
    """

    order: np.ndarray
    types: np.ndarray
    moves: tuple[Move, ...] = field(repr=False)
    interval_mm: float
    interval_s: float
    lifts: int
    method: str
    solver_s: float
    optimal: bool

    def total_time_s(self, contact_time_s: float) -> float:
        """Whole plan time: grinding (``contact_time_s``) plus the moves [s]."""
        return contact_time_s + self.interval_s


def _build(ends, order, types, model: MoveModel, method: str, solver_s: float, optimal: bool) -> Sequence:
    ends = np.asarray(ends, float)
    order = np.asarray(order, int)
    types = np.asarray(types, int)
    moves = []
    if len(order):
        b = ends[order[0], types[order[0]] - 1, 0]
        L, T = model.from_start(b)
        moves.append(Move(np.asarray(model.params.start_mm, float), b, float(L[0]), float(T[0]), True))
        for i, j in zip(order[:-1], order[1:]):
            a, b = ends[i, types[i] - 1, 1], ends[j, types[j] - 1, 0]
            moves.append(Move(a, b, float(model.length(a, b)[0]), float(model.time(a, b)[0]),
                              bool(model.lifted(a, b)[0])))
    return Sequence(order, types, tuple(moves), float(sum(m.length_mm for m in moves)),
                    float(sum(m.time_s for m in moves)), int(sum(m.lifted for m in moves[1:])), method, solver_s,
                    optimal)


# ------------------------------------------------------------------------------------------- exact

def best_types(costs: Costs, order) -> tuple[np.ndarray, float]:
    """The best path types for a fixed order: exact dynamic programme over positions, O(16 n)."""
    order = np.asarray(order, int)
    n = len(order)
    types = np.ones(costs.n, int)
    if n == 0:
        return types, 0.0
    acc = costs.first[order[0]].copy()
    back = np.zeros((n, 4), int)
    for k in range(1, n):
        step = acc[:, None] + costs.between[order[k - 1], :, order[k], :]     # (4 prev, 4 next)
        back[k] = np.argmin(step, axis=0)
        acc = step[back[k], np.arange(4)]
    t = int(np.argmin(acc))
    best = float(acc[t])
    for k in range(n - 1, -1, -1):
        types[order[k]] = t + 1
        t = back[k, t]
    return types, best


def solve_exact(costs: Costs) -> tuple[np.ndarray, np.ndarray, float]:
    """Optimal (order, types, cost) by dynamic programming over subsets; n <= EXACT_MAX."""
    n = costs.n
    if n == 0:
        return np.zeros(0, int), np.ones(0, int), 0.0
    if n > EXACT_MAX:
        raise InputError(f"the exact method takes at most {EXACT_MAX} cells, got {n}: use 'heuristic'")
    S = 4 * n
    C = costs.between.reshape(S, S)
    full = (1 << n) - 1
    dp = np.full((1 << n, S), np.inf)
    parent = np.full((1 << n, S), -1, dtype=np.int32)
    for j in range(n):
        dp[1 << j, 4 * j:4 * j + 4] = costs.first[j]
    cell_of_state = np.repeat(np.arange(n), 4)
    for mask in range(1, full + 1):
        cur = dp[mask]
        live = np.flatnonzero(np.isfinite(cur))
        if live.size == 0:
            continue
        cand = cur[live, None] + C[live]                       # (live, S)
        arg = np.argmin(cand, axis=0)
        best = cand[arg, np.arange(S)]
        outside = ((mask >> cell_of_state) & 1) == 0
        for s in np.flatnonzero(outside):
            nm = mask | (1 << cell_of_state[s])
            if best[s] < dp[nm, s]:
                dp[nm, s] = best[s]
                parent[nm, s] = live[arg[s]]
    s = int(np.argmin(dp[full]))
    cost = float(dp[full, s])
    order, types = [], np.ones(n, int)
    mask = full
    while s >= 0:
        c = s // 4
        order.append(c)
        types[c] = s % 4 + 1
        prev = int(parent[mask, s])
        mask &= ~(1 << c)
        s = prev
    return np.array(order[::-1], int), types, cost


# ------------------------------------------------------------------------------------------- heuristic

def batch_costs(costs: Costs, orders: np.ndarray) -> np.ndarray:
    """Cost (B,) [s] of each order (B, n) with its best types (the DP of :func:`best_types`, batched)."""
    orders = np.asarray(orders, int)
    acc = costs.first[orders[:, 0]]                                   # (B, 4)
    for k in range(1, orders.shape[1]):
        step = acc[:, :, None] + costs.between[orders[:, k - 1], :, orders[:, k], :]   # (B, 4, 4)
        acc = step.min(axis=1)
    return acc.min(axis=1)


@functools.lru_cache(maxsize=64)
def _neighbour_positions(n: int, window: int = 0) -> np.ndarray:
    """Position permutations (B, n) of all relocate, swap and reversal moves of an order of length n; with
    ``window`` > 0 only those that move a cell at most ``window`` places (B ~ 3 n window instead of 2 n^2)."""
    base = np.arange(n)
    out = []
    reach = n if window <= 0 else window
    for i in range(n):
        rest = np.delete(base, i)
        for j in range(max(0, i - reach), min(n, i + reach + 1)):
            if j != i:
                out.append(np.insert(rest, j, i))
        for j in range(i + 1, min(n, i + reach + 1)):
            sw = base.copy()
            sw[i], sw[j] = sw[j], sw[i]
            out.append(sw)
            if j > i + 1:
                rv = base.copy()
                rv[i:j + 1] = rv[i:j + 1][::-1]
                out.append(rv)
    return np.unique(np.array(out, int), axis=0)


def _neighbours(order: np.ndarray, window: int = 0) -> np.ndarray:
    """The relocate, swap and reversal neighbours (B, n) of an order (within ``window`` places when > 0)."""
    return order[_neighbour_positions(len(order), window)]


def _local_search(costs: Costs, order: np.ndarray) -> tuple[np.ndarray, float]:
    """Best-improvement descent over the neighbours, every candidate priced with its best types: all of them up
    to LOCAL_FULL_MAX cells, beyond it those within LOCAL_WINDOW places (the full neighbourhood of a real wheel's
    hundreds of cells is 10^5 orders a step); at most LOCAL_MAX_STEPS steps, and beyond LOCAL_FULL_MAX cells as
    many as LOCAL_WORK allows (each step prices ~3 n window orders of n cells)."""
    best = float(batch_costs(costs, order[None])[0])
    if len(order) < 2:
        return order, best
    window = 0 if len(order) <= LOCAL_FULL_MAX else LOCAL_WINDOW
    steps = LOCAL_MAX_STEPS if len(order) <= LOCAL_FULL_MAX else max(int(LOCAL_WORK / (len(order) ** 2 * window)), 1)
    for _ in range(steps):
        cand = _neighbours(order, window)
        c = batch_costs(costs, cand)
        k = int(np.argmin(c))
        if c[k] >= best - 1e-12:
            break
        order, best = cand[k], float(c[k])
    return order, best


def _greedy(costs: Costs) -> list[int]:
    """Nearest neighbour over (cell, type) from the start."""
    n = costs.n
    left = set(range(n))
    j, t = np.unravel_index(np.argmin(costs.first), costs.first.shape)
    order = [int(j)]
    left.discard(int(j))
    while left:
        idx = sorted(left)
        sub = costs.between[j, t][idx]                       # (len, 4)
        k, t2 = np.unravel_index(np.argmin(sub), sub.shape)
        j, t = idx[k], t2
        order.append(int(j))
        left.discard(int(j))
    return order


def solve_heuristic(costs: Costs, seed: int = 0, restarts: int = 4) -> tuple[np.ndarray, np.ndarray, float]:
    """Local search over orders with exact types per order, from a greedy and ``restarts`` seeded starts."""
    n = costs.n
    if n == 0:
        return np.zeros(0, int), np.ones(0, int), 0.0
    rng = np.random.default_rng(seed)
    # Random starts pay off on a few dozen cells; on hundreds the windowed descent from them is long and poor.
    starts = [np.array(_greedy(costs), int)] + [rng.permutation(n) for _ in range(restarts if n <= LOCAL_FULL_MAX
                                                                                   else 0)]
    best_order, best = None, np.inf
    for s in starts:
        o, c = _local_search(costs, s)
        if c < best - 1e-12:
            best_order, best = o, c
    types, cost = best_types(costs, best_order)
    return np.array(best_order, int), types, cost


# ------------------------------------------------------------------------------------------- GA + TSP

def _tsp_open(costs: Costs, types: np.ndarray, seed: int) -> tuple[list[int], float]:
    """Best order for fixed types: an open asymmetric TSP from the start node (python-tsp)."""
    from python_tsp.exact import solve_tsp_dynamic_programming
    from python_tsp.heuristics import solve_tsp_local_search
    n = costs.n
    t = np.asarray(types, int) - 1
    D = np.zeros((n + 1, n + 1))
    D[0, 1:] = costs.first[np.arange(n), t]
    D[1:, 1:] = costs.between[np.arange(n)[:, None], t[:, None], np.arange(n)[None, :], t[None, :]]
    np.fill_diagonal(D, 0.0)
    D[:, 0] = 0.0                                           # open path: no return to the start
    if n <= 9:
        perm, dist = solve_tsp_dynamic_programming(D)
    else:
        # python-tsp's 2-opt draws from Python's global `random`: seed it, and restore its state after.
        state = random.getstate()
        random.seed(seed)
        try:
            x0 = [0]                                       # nearest neighbour from the start node
            left = set(range(1, n + 1))
            while left:
                x0.append(min(sorted(left), key=lambda j: D[x0[-1], j]))
                left.discard(x0[-1])
            perm, dist = solve_tsp_local_search(D, x0=x0, perturbation_scheme="two_opt")
        finally:
            random.setstate(state)
    k = perm.index(0)
    perm = perm[k:] + perm[:k]
    return [p - 1 for p in perm[1:]], float(dist)


def solve_ga_tsp(costs: Costs, seed: int = 0, generations: int = 30, population: int = 16
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """The paper's method: GA (pygad) over the types, TSP (python-tsp) for the order of each."""
    import pygad
    n = costs.n
    if n == 0:
        return np.zeros(0, int), np.ones(0, int), 0.0
    cache: dict[tuple, tuple[list[int], float]] = {}

    def evaluate(types) -> tuple[list[int], float]:
        key = tuple(int(x) for x in types)
        if key not in cache:
            cache[key] = _tsp_open(costs, np.array(key), seed)
        return cache[key]

    def fitness(ga, solution, idx):
        return -evaluate(solution)[1]

    ga = pygad.GA(num_generations=generations, num_parents_mating=max(2, population // 2), sol_per_pop=population,
                  num_genes=n, gene_space=[1, 2, 3, 4], gene_type=int, fitness_func=fitness, random_seed=seed,
                  mutation_percent_genes=max(100.0 / n, 10.0), suppress_warnings=True)
    ga.run()
    sol, _, _ = ga.best_solution()
    types = np.array([int(x) for x in sol], int)
    order, cost = evaluate(types)
    return np.array(order, int), types, cost


# ------------------------------------------------------------------------------------------- entry point

def sequence(ends: np.ndarray, model: MoveModel = MoveModel(), method: Method = "auto", seed: int = 0
             ) -> Sequence:
    """Choose the path type of every cell and the order of the cells (see the module docstring).

    ends : (n, 4, 2, 3) [mm], start and end of each cell's four path types; seed : for every random choice.
    """
    if method not in METHODS:
        raise InputError(f"sequencing method = {method!r}: expected one of {METHODS}")
    ends = np.asarray(ends, float).reshape(-1, 4, 2, 3) if np.size(ends) else np.zeros((0, 4, 2, 3))
    if not np.isfinite(ends).all():
        raise InputError("cell ends hold nan or inf")
    n = ends.shape[0]
    t0 = time.perf_counter()
    costs = move_costs(ends, model)
    chosen = method if method != "auto" else ("exact" if n <= EXACT_MAX else "heuristic")
    if chosen == "exact":
        order, types, _ = solve_exact(costs)
    elif chosen == "heuristic":
        order, types, _ = solve_heuristic(costs, seed)
    elif chosen == "ga_tsp":
        order, types, _ = solve_ga_tsp(costs, seed)
    else:
        order, types = np.arange(n), np.ones(n, int)
    if chosen in ("heuristic", "ga_tsp") and costs.total(np.arange(n), np.ones(n, int)) < costs.total(order, types):
        order, types = np.arange(n), np.ones(n, int)       # never worse than the plain order
    wall = time.perf_counter() - t0
    log.info("sequencing: %d cells by %s in %.3f s", n, chosen, wall)
    return _build(ends, order, types, model, chosen, wall, chosen == "exact")


def random_ends(n: int, seed: int, size_mm: float = 400.0) -> np.ndarray:
    """A random instance: n rectangular cells on a plane, each with k parallel passes (ends (n, 4, 2, 3))."""
    rng = np.random.default_rng(seed)
    out = np.zeros((n, 4, 2, 3))
    for c in range(n):
        centre = rng.uniform(0, size_mm, 2)
        ang = rng.uniform(0, np.pi)
        d, nrm = np.array([np.cos(ang), np.sin(ang)]), np.array([-np.sin(ang), np.cos(ang)])
        length, width = rng.uniform(20, 120), rng.uniform(10, 80)
        k = int(rng.integers(1, 8))
        first = centre - nrm * width / 2
        last = centre + nrm * width / 2
        fs, fe = first - d * length / 2, first + d * length / 2
        ls, le = last - d * length / 2, last + d * length / 2
        out[c] = ends_from_corners(fs, fe, ls, le, k, z=0.0)
    return out


