"""The chain relaxation (nlpsec.relax.chain): its cells, compatibility, programme and refinement.

A bound below a feasible AESR is a failing test: no tolerance is ever widened for it.
"""

import math

import numpy as np
import pytest
from conftest import CLOSE58, TINY50, TURN67, WEAK121, random_designs, scenarios
from hypothesis import given, settings
from hypothesis import strategies as st

from nlpsec import Scenario, aesr, check_feasible, solve, upper_bound
from nlpsec.model import dispersion_coefficients, distances_sq, rate_bracket
from nlpsec.primal import project_path
from nlpsec.relax import ChainRelaxation, design_lambda, lambda_ceiling
from nlpsec.relax.chain import IDLE_VALUE
from nlpsec.relax.chain import refine as chain_refine
from nlpsec.relax.chain.cells import shrink_to_set
from nlpsec.relax.chain.compat import max_compatible
from nlpsec.relax.chain.refine import MIXED_SPLIT_RATIO, POWER_SPLIT_RATIO
from nlpsec.relax.slots import REL, Slots


@pytest.mark.parametrize("seed", range(3))
def test_shrunk_cells_keep_every_point_of_the_reachable_set(seed):

    s = Slots.of(Scenario.paper(T=25.0), 1e-6)
    rng = np.random.default_rng(seed)
    k = 4000
    slot = rng.integers(0, s.N, k)
    x_lo, x_hi, y_lo, y_hi = (a[slot] for a in s.bounding_box())
    # random boxes around the sets' bounding boxes, many on their boundary
    x0 = x_lo + (x_hi - x_lo) * rng.uniform(-0.2, 1.0, k)
    y0 = y_lo + (y_hi - y_lo) * rng.uniform(-0.2, 1.0, k)
    w = rng.exponential(5.0, k)
    cells = np.column_stack([x0, x0 + w, y0, y0 + w * rng.uniform(0.2, 5.0, k)])
    out = shrink_to_set(s, slot, cells)
    assert np.all(out[:, 0] >= cells[:, 0]) and np.all(out[:, 1] <= cells[:, 1])
    assert np.all(out[:, 2] >= cells[:, 2]) and np.all(out[:, 3] <= cells[:, 3])
    # points of the cell that lie in S_n (both discs) must lie in the shrunk cell
    u, v = rng.random((2, k, 200))
    px = cells[:, [0]] + (cells[:, [1]] - cells[:, [0]]) * u
    py = cells[:, [2]] + (cells[:, [3]] - cells[:, [2]]) * v
    inside = np.ones(px.shape, dtype=bool)
    for c, r in s.discs:
        inside &= (px - c[0]) ** 2 + (py - c[1]) ** 2 <= r[slot][:, None] ** 2
    kept = ((px >= out[:, [0]]) & (px <= out[:, [1]]) & (py >= out[:, [2]]) & (py <= out[:, [3]]))
    assert inside.any() and np.all(kept[inside])
    # and the shrinking does something: some boundary cells lose area
    def area(c):
        return (c[:, 1] - c[:, 0]) * (c[:, 3] - c[:, 2])

    assert np.mean(area(out) < 0.99 * area(cells)) > 0.1


@pytest.mark.parametrize("seed", range(4))
def test_max_over_compatible_boxes_equals_the_brute_force_maximum(seed):

    rng = np.random.default_rng(seed)

    def boxes(k):
        x, y = rng.uniform(0, 60, k), rng.uniform(0, 60, k)
        w, h = rng.exponential(2.0, k), rng.exponential(2.0, k)
        return np.column_stack([x, x + w, y, y + h])

    A, B = boxes(700), boxes(500)
    B[:40, :2] += 200.0          # out of reach of every A box
    FA = rng.normal(size=700)
    FA[rng.random(700) < 0.1] = -np.inf
    reach2 = 10.0**2
    best, src = max_compatible(A, FA, B, reach2)
    dx = np.maximum(np.maximum(A[None, :, 0] - B[:, None, 1], B[:, None, 0] - A[None, :, 1]), 0.0)
    dy = np.maximum(np.maximum(A[None, :, 2] - B[:, None, 3], B[:, None, 2] - A[None, :, 3]), 0.0)
    ok = dx * dx + dy * dy <= reach2
    want = np.where(ok, FA[None, :], -np.inf).max(axis=1)
    assert np.array_equal(best, want)
    has = src >= 0
    assert np.array_equal(has, want > -np.inf) and np.all(FA[src[has]] == best[has])
    assert np.all(ok[np.flatnonzero(has), src[has]])
    assert 0 < has.sum() < B.shape[0]     # both outcomes occur


def _gaps2(own, frame, other, other_frame):
    """(len(other), len(own)): the squared distance, on the axes of ``frame``, between
    each box of ``own`` (u0, u1, v0, v1 in that frame) and the projection of the corners
    of each box of ``other`` (in ``other_frame``): never more than the true distance."""
    (c, s), (oc, os_) = frame, other_frame
    u = np.stack([other[:, 0], other[:, 1], other[:, 0], other[:, 1]], axis=1)
    v = np.stack([other[:, 2], other[:, 2], other[:, 3], other[:, 3]], axis=1)
    x, y = oc * u - os_ * v, os_ * u + oc * v
    pu, pv = c * x + s * y, -s * x + c * y
    gu = np.maximum(np.maximum(own[None, :, 0] - pu.max(1)[:, None], pu.min(1)[:, None] - own[None, :, 1]), 0)
    gv = np.maximum(np.maximum(own[None, :, 2] - pv.max(1)[:, None], pv.min(1)[:, None] - own[None, :, 3]), 0)
    return gu * gu + gv * gv


@pytest.mark.parametrize("seed", range(3))
def test_the_tree_search_matches_brute_force_on_clustered_boxes_with_floors(seed):
    # what the chain's late rounds look like: many tiny boxes in a cluster at the edge
    # of reach of another, larger boxes around, ties in the values, -inf values, floors
    # (the jumps over skippable slots), and boxes in two frames: the best value and the
    # first index of it (stable order by decreasing value), as over every pair

    rng = np.random.default_rng(seed)

    def boxes(k_tiny, k_mid, k_big, centre):
        parts = []
        for k, size, spread in ((k_tiny, 0.005, 1.0), (k_mid, 0.5, 15.0), (k_big, 40.0, 60.0)):
            u, v = centre[0] + rng.uniform(-spread, spread, k), centre[1] + rng.uniform(-spread, spread, k)
            parts.append(np.column_stack([u, u + rng.uniform(0, size, k), v, v + rng.uniform(0, size, k)]))
        return np.vstack(parts)

    reach2 = 10.0 ** 2
    A, B = boxes(3000, 300, 20, (0.0, 0.0)), boxes(1500, 200, 10, (10.0, 0.5))
    FA = np.round(rng.normal(size=A.shape[0]), 1)          # ties
    FA[rng.random(A.shape[0]) < 0.05] = -np.inf
    floor = np.where(rng.random(B.shape[0]) < 0.3, -np.inf, rng.normal(size=B.shape[0]))
    rank = np.argsort(np.argsort(-FA, kind="stable"))
    ta, tb = rng.uniform(-0.4, 0.4, 2)
    for frames in (None, ((np.cos(ta), np.sin(ta)), (np.cos(tb), np.sin(tb)))):
        fa, fb = frames if frames else ((1.0, 0.0), (1.0, 0.0))
        gap2 = np.maximum(_gaps2(A, fa, B, fb), _gaps2(B, fb, A, fa).T)
        counts = (FA[None, :] > floor[:, None]) & (FA[None, :] > -np.inf)
        best, src = max_compatible(A, FA, B, reach2, frames=frames, floor=floor)
        # exact in reach, and within the search's widening of the reach (4e-6 of the
        # boxes' scale, about 1e-4 m here): a pair in between may count or not
        for reach_, check in ((reach2, "at least"), ((math.sqrt(reach2) + 1e-3) ** 2, "at most")):
            ok = counts & (gap2 <= reach_)
            has = ok.any(axis=1)
            want = np.argmin(np.where(ok, rank[None, :], A.shape[0]), axis=1)
            value = np.where(has, FA[want], -np.inf)
            assert np.all(best >= value) if check == "at least" else np.all(best <= value)
            if check == "at least":
                same = (src == np.where(has, want, -1)) & (best == value)
                assert same.mean() > 0.99       # all but the pairs at the edge of the widening
        found = src >= 0
        assert np.all(FA[src[found]] == best[found]) and np.all(counts[found, src[found]])
        assert np.all(gap2[found, src[found]] <= (math.sqrt(reach2) + 1e-3) ** 2)
        assert 0 < has.sum() < has.size        # both outcomes occur


def test_a_chain_built_past_its_deadline_is_quick_and_valid():
    import time

    s = Scenario.paper(T=25.0)
    b = upper_bound(s, pivot_evals=0)
    c = ChainRelaxation(s, b.lam, deadline=time.perf_counter())   # every cell cut at once
    st = c.refine(0.0, target=0.0, work_limit=1)
    best = max(aesr(s, q, p) for q, p in random_designs(s, np.random.default_rng(5), 20))
    assert best > 0 and st.value >= best


def _rotated(box, c, s):
    """Points (k, 2) spread over a box (u0, u1, v0, v1) of a frame (cos c, sin s), corners included."""
    t = np.linspace(0, 1, 7)
    u, v = np.meshgrid(box[0] + t * (box[1] - box[0]), box[2] + t * (box[3] - box[2]))
    u, v = u.ravel(), v.ravel()
    return np.column_stack([c * u - s * v, s * u + c * v])


@pytest.mark.parametrize("seed", range(3))
def test_boxes_in_two_frames_are_compatible_whenever_two_of_their_points_are(seed):

    rng = np.random.default_rng(seed)
    ta, tb = rng.uniform(-np.pi, np.pi, 2)
    fa, fb = (np.cos(ta), np.sin(ta)), (np.cos(tb), np.sin(tb))

    def boxes(k):
        u, v = rng.uniform(-30, 30, k), rng.uniform(-30, 30, k)
        return np.column_stack([u, u + rng.exponential(2.0, k), v, v + rng.exponential(2.0, k)])

    A, B = boxes(150), boxes(120)
    B[:10, :2] += 200.0          # out of reach of every A box
    FA = rng.normal(size=150)
    reach2 = 8.0**2
    best, _ = max_compatible(A, FA, B, reach2, frames=(fa, fb))
    pa = [_rotated(a, *fa) for a in A]
    near = 0
    for j, b in enumerate(B):
        pb = _rotated(b, *fb)
        for i, a in enumerate(A):
            d2 = np.min(np.sum((pa[i][:, None, :] - pb[None, :, :]) ** 2, axis=2))
            if d2 <= reach2:          # two points within reach: the pair must count
                near += 1
                assert best[j] >= FA[i]
    assert near > 0 and np.any(best == -np.inf)
    # one frame for both: the exact box distance, as without frames
    same, _ = max_compatible(A, FA, B, reach2, frames=(fa, fa))
    plain, _ = max_compatible(A, FA, B, reach2)
    assert np.array_equal(same, plain)


def test_a_chain_in_frames_covers_every_point_and_bounds_every_design():

    s = Scenario.paper(T=25.0)
    rng = np.random.default_rng(11)
    designs = list(random_designs(s, rng, 30))
    along = designs[0][0]                        # any trajectory orients the frames
    b = upper_bound(s, pivot_evals=0)
    c = ChainRelaxation(s, b.lam, along=along)
    assert c.frames.rotated
    st = c.refine(0.0, target=0.0, work_limit=1_000_000)   # no pruning: every cell stays
    # every point of every design lies in a cell of its slot (in that slot's frame), or,
    # in a skippable slot, where no power earns more than IDLE_VALUE (a zero cell, dropped)
    grid = np.linspace(0.0, s.p_max, 401)
    for q, _ in designs[:10]:
        db, de = distances_sq(s, q)
        g = np.max(np.nan_to_num(rate_bracket(s.xi0 * grid[None, :] / db[:, None],
                                              s.xi0 * grid[None, :] / de[:, None],
                                              *dispersion_coefficients(s)), nan=0.0) - b.lam * grid, axis=1)
        assert np.all(g[np.setdiff1d(np.arange(s.N), c.active)] <= IDLE_VALUE)   # idle or skipped
        for n in c.active:
            u = c.frames.cos[n] * q[n, 0] + c.frames.sin[n] * q[n, 1]
            v = -c.frames.sin[n] * q[n, 0] + c.frames.cos[n] * q[n, 1]
            cells = c.cells[c.slot == n]
            tol = 1e-9 * (1 + abs(u) + abs(v))
            inside = ((cells[:, 0] - tol <= u) & (u <= cells[:, 1] + tol)
                      & (cells[:, 2] - tol <= v) & (v <= cells[:, 3] + tol))
            assert inside.any() or (c.skip[n] and g[n] <= IDLE_VALUE), (n, q[n], g[n])
    best = max(aesr(s, q, p) for q, p in designs)
    ref = solve(s, backend="nlp", starts=2, workers=1)
    assert st.value >= max(best, ref.aesr) and math.isfinite(st.value)
    assert st.rounds >= 2


@pytest.fixture(scope="module")
def design42():
    s = Scenario.paper(T=42.0)
    return s, solve(s, backend="nlp", starts=2, workers=1)


@pytest.mark.parametrize("threads", [1, 2])
def test_cells_pruned_at_the_target_keep_the_bound_above_designs_below_it(design42, threads):
    # the chain prunes every cell whose best chain is below the target, which lies above
    # the incumbent; a design between the two (here the NLP's, with the incumbent set 5 %
    # below it) passes through pruned cells, and the bound must still be above it. Two
    # threads (the DP's passes and the cells' values side by side) give the same bound and
    # the same work.

    s, sol = design42
    lam = design_lambda(s, sol.trajectory, lam_hi=lambda_ceiling(Slots.of(s, 1e-6)))
    c = ChainRelaxation(s, lam, along=sol.trajectory, cell_rtol=1e-3, threads=threads)
    st = c.refine(0.95 * sol.aesr, target=1.003 * sol.aesr, work_limit=200_000_000)
    assert st.reason == "target" and c.pruned > 0
    assert sol.aesr <= st.value <= 1.003 * sol.aesr
    # refined on (target 0: until no cell is left), the bound stays above the design:
    # once its cells are pruned it rests on the largest chain pruned
    again = c.refine(0.95 * sol.aesr, target=0.0, work_limit=4_000_000)
    assert again.value >= sol.aesr
    if threads == 2:
        one = ChainRelaxation(s, lam, along=sol.trajectory, cell_rtol=1e-3, threads=1)
        alone = one.refine(0.95 * sol.aesr, target=1.003 * sol.aesr, work_limit=200_000_000)
        assert alone.value == st.value and alone.work == st.work   # the DP's visits counted per pass


@pytest.mark.parametrize("value", [0, -1, 1.5, True])
def test_chain_threads_must_be_a_positive_integer(value):

    with pytest.raises(ValueError, match="threads must be an integer >= 1"):
        ChainRelaxation(Scenario.paper(T=42.0), 1.0, threads=value)


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs os.fork")
def test_a_forked_child_runs_a_threaded_chain(monkeypatch):
    # the chain's thread lives in a module-level executor; fork copies the executor but
    # not its thread, so a child that used it would wait for ever (multiprocessing forks
    # by default on Linux before Python 3.14). The child gets a fresh executor.
    import multiprocessing
    import warnings

    from nlpsec.relax import threads
    from nlpsec.relax.chain import refine

    monkeypatch.setattr(refine, "THREAD_CELLS", 64)    # the threaded path on a small chain
    s = Scenario.paper(T=25.0)
    lam = upper_bound(s, pivot_evals=0).lam

    def run():
        return ChainRelaxation(s, lam, threads=2).refine(0.0, target=0.0, work_limit=800_000).rounds

    assert run() >= 1 and threads._EXECUTOR is not None       # the parent's thread exists
    ctx = multiprocessing.get_context("fork")
    q = ctx.Queue()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)   # fork with a thread alive
        p = ctx.Process(target=lambda: q.put(run()))
        p.start()
    p.join(60)
    hung = p.is_alive()
    if hung:
        p.kill()
        p.join()
    assert not hung and p.exitcode == 0 and q.get(timeout=5) >= 1


def _lagrangian_values(s, lam, trajectories):
    """(1 - eps_b) [λ P_bar + mean_n g(q_n)] at each trajectory (g on a power grid: a
    value the chain must bound, since it bounds the maximum over powers)."""
    grid = np.linspace(0.0, s.p_max, 801)
    out = []
    for q in trajectories:
        db, de = distances_sq(s, q)
        R = np.nan_to_num(rate_bracket(s.xi0 * grid[None, :] / db[:, None], s.xi0 * grid[None, :] / de[:, None],
                                       *dispersion_coefficients(s)), nan=0.0)
        g = np.maximum(np.max(R - lam * grid, axis=1), 0.0)
        out.append((1 - s.eps_bob) * (lam * s.p_avg + np.mean(g)))
    return np.asarray(out)


def test_skippable_slots_keep_every_trajectory_below_the_chain():
    # zero cells leave the DP and chains jump over their slots; every feasible trajectory,
    # including those through the dropped zero cells, must stay below the chain's bound.
    # Trajectories: the chain's own best paths and random perturbations of them, made
    # feasible by project_path, so that they run through the positive region and beside it

    s = Scenario.paper(**TINY50)
    rng = np.random.default_rng(5)
    chain = ChainRelaxation(s, 0.0)
    paths = []
    for _ in range(6):
        st = chain.refine(0.0, target=0.0, work_limit=300_000)
        paths.append(st.path)
    assert chain.skip.any() and st.value > 0
    trajs = []
    for p in paths:
        for scale in (0.0, 0.3, 1.0, 3.0):
            q = project_path(s, p + rng.normal(0.0, scale, p.shape))
            assert check_feasible(s, q, np.zeros(s.N)).ok
            trajs.append(q)
    values = _lagrangian_values(s, 0.0, trajs)
    assert np.max(values) > 0.5 * st.value        # the trajectories reach the positive region
    assert np.all(values <= st.value)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_chain_dp_with_jumps_matches_a_brute_force_chain(seed):
    # the DP against the rule it implements, over every pair of cells: a chain visits a
    # cell of every kept slot, may jump over skippable ones (cells of slots n < m within
    # (m - n) moves), may start after and end before skippable slots only

    s = Scenario.paper(**TINY50)
    rng = np.random.default_rng(seed)
    chain = ChainRelaxation(s, 0.0)
    chain.refine(0.0, target=0.0, work_limit=250_000, max_cells=3000)
    act = chain.active
    chain.skip[:] = False
    chain.skip[act[rng.random(act.size) < 0.75]] = True
    # the skippable slots lose most of their cells (as their zero cells leave) and are
    # worth little, so that chains must jump, and over several slots
    skipped = chain.skip[chain.slot]
    chain._drop(skipped & (rng.random(chain.slot.size) < 0.9))
    skipped = chain.skip[chain.slot]
    chain.value = np.where(skipped, rng.uniform(0.0, 0.02, chain.slot.size), rng.uniform(0.0, 1.0, chain.slot.size))
    chain._dp = None
    dp = chain._chains()
    total, through = dp.total, dp.through
    const = chain.idle_sum + IDLE_VALUE * np.count_nonzero(chain.skip)
    c, slot, v = chain.cells, chain.slot, chain.value
    pos = {n: k for k, n in enumerate(act)}
    kidx = np.array([pos[n] for n in slot])
    kept = ~chain.skip[act]

    def brute(widen, backward=False):
        """Best chain value ending (or, backward, starting) at each cell."""
        order = kidx if not backward else act.size - 1 - kidx     # position along the pass
        kept_p = kept if not backward else kept[::-1]
        F = np.full(v.size, -np.inf)
        for i in np.argsort(order, kind="stable"):
            k = order[i]
            best = 0.0 if not kept_p[:k].any() else -np.inf
            # the slots a chain may come from: earlier ones with no kept slot in between
            ok_k = np.array([kk < k and not kept_p[kk + 1:k].any() for kk in range(act.size)])
            j = np.flatnonzero(ok_k[order])
            gx = np.maximum(np.maximum(c[j, 0] - c[i, 1], c[i, 0] - c[j, 1]), 0.0)
            gy = np.maximum(np.maximum(c[j, 2] - c[i, 3], c[i, 2] - c[j, 3]), 0.0)
            reach = np.abs(slot[i] - slot[j]) * chain.s.step_relaxed * (1 + REL) * widen
            near = gx * gx + gy * gy <= reach * reach
            F[i] = v[i] + max(best, np.max(F[j[near]], initial=-np.inf))
        return F

    def through_and_total(widen):
        F, Bk = brute(widen), brute(widen, backward=True)
        ends = np.array([not kept[k + 1:].any() for k in kidx])
        return F + Bk - v + const, np.max(F[ends]) + const

    assert not chain.frames.rotated and chain.skip[act].any() and (~chain.skip[act]).any()
    # the DP widens the reach by 4e-6 of the boxes' coordinates (float32 rounding): a few
    # more pairs, never fewer; 1e-3 of a move covers that here
    (lo_through, lo_total), (hi_through, hi_total) = through_and_total(1.0), through_and_total(1.0 + 1e-3)
    assert lo_total - 1e-9 <= total <= hi_total + 1e-9
    assert np.all(lo_through - 1e-9 <= through) and np.all(through <= hi_through + 1e-9)


@pytest.fixture(scope="module")
def weak121():
    s = Scenario.paper(**WEAK121)
    sol = solve(s, backend="nlp", starts=4, workers=1)
    lam = design_lambda(s, sol.trajectory, lam_hi=lambda_ceiling(Slots.of(s)))
    return s, sol, lam


def _chain_with_idle_slots(s, sol, lam, share):
    """The chain on WEAK121 with IDLE_SHARE = ``share``, pruned at a target 0.3 % above the
    NLP's design from an incumbent 1 % below it: (chain, state, the gap in sum units)."""
    old = chain_refine.IDLE_SHARE
    chain_refine.IDLE_SHARE = share
    try:
        c = ChainRelaxation(s, lam, along=sol.trajectory, cell_rtol=2.5e-4)
        inc, target = 0.99 * sol.aesr, 1.003 * sol.aesr
        st_ = c.refine(inc, target=target, work_limit=3_000_000)
    finally:
        chain_refine.IDLE_SHARE = old
    return c, st_, (target - inc) / (1 - s.eps_bob) * s.N


def test_slots_made_idle_keep_every_trajectory_below_the_chain(weak121):
    # the slots far from the turn, whose cells are worth about 1e-7 each, leave the
    # programme (each adds its largest cell value); every feasible trajectory, the NLP's,
    # perturbations of it and of the chain's best path, and random ones, stays below the
    # bound, and the idle slots' constants stay within IDLE_SHARE of the gap

    s, sol, lam = weak121
    c, st_, gap = _chain_with_idle_slots(s, sol, lam, chain_refine.IDLE_SHARE)
    idle = np.setdiff1d(np.arange(s.N), c.active)
    assert idle.size > 40 and 0 < c.idle_extra <= chain_refine.IDLE_SHARE * gap
    assert c.pruned > 0 and st_.value >= sol.aesr
    rng = np.random.default_rng(3)
    trajs = [sol.trajectory]
    for base in (sol.trajectory, st_.path):
        for scale in (0.3, 1.0, 3.0, 10.0):
            q = project_path(s, base + rng.normal(0.0, scale, base.shape))
            assert check_feasible(s, q, np.zeros(s.N)).ok
            trajs.append(q)
    trajs += [q for q, _ in random_designs(s, rng, 5)]
    values = _lagrangian_values(s, lam, trajs)
    assert values[0] >= 0.999 * sol.aesr          # the NLP's trajectory is near the bound
    assert np.all(values <= st_.value)
    # without idle slots beyond the first, those slots stay in the programme
    c0, _, _ = _chain_with_idle_slots(s, sol, lam, 0.0)
    assert c0.idle_extra == 0.0 and c0.active.size > c.active.size + 40


def test_a_round_splits_at_least_the_cells_its_dp_costs_and_the_bound_holds(weak121):
    # every round after the first splits at least as many of the cells worth splitting as
    # a DP over the cells alive costs in boxes (at the last DP's work per cell and the
    # last round's boxes per split cell), or all of them where fewer are worth it, within
    # the round's budget; the bound still covers the NLP's design and trajectories around it

    s, sol, lam = weak121
    c = ChainRelaxation(s, lam, along=sol.trajectory, cell_rtol=2.5e-4)
    rounds = []
    choose = c._choose_splits

    def spy(dp, thr, max_cells):
        lo = thr if math.isfinite(thr) else float(np.min(dp.through))
        cut = lo + chain_refine.SPLIT_FRACTION * (dp.total - lo)
        size = np.maximum(c.cells[:, 1] - c.cells[:, 0], c.cells[:, 3] - c.cells[:, 2])
        worth = int(np.count_nonzero((dp.through >= cut) & (size > c.min_size)))
        bps, cells, dp_cost = c.boxes_per_split, c.cells.shape[0], c.dp_cost()
        split, why = choose(dp, thr, max_cells)
        per_round = max(chain_refine.MAX_SPLITS_PER_ROUND, int(chain_refine.SPLITS_PER_CELL * cells))
        rounds.append((bps, dp_cost, worth, 0 if split is None else int(np.count_nonzero(split)),
                       min(max_cells - cells, 3 * per_round) // 3))
        return split, why

    c._choose_splits = spy
    state = c.refine(0.99 * sol.aesr, target=1.003 * sol.aesr, work_limit=3_000_000)
    later = [r for r in rounds if r[0] is not None and r[2] > 0]
    assert len(later) >= 3
    for bps, dp_cost, worth, made, budget in later:
        assert made >= min(int(dp_cost / bps), worth, budget)
    rng = np.random.default_rng(5)
    trajs = [sol.trajectory] + [project_path(s, sol.trajectory + rng.normal(0.0, scale, sol.trajectory.shape))
                                for scale in (0.3, 1.0, 3.0)]
    assert all(check_feasible(s, q, np.zeros(s.N)).ok for q in trajs)
    assert np.all(_lagrangian_values(s, lam, trajs) <= state.value)


@pytest.mark.parametrize("limit", [1_000_000, 3_000_000, 6_000_000])
def test_the_chain_keeps_near_its_work_limit(weak121, limit):
    # a round keeps only the splits that fit, with the DP after them, in the work left
    # (estimated from the last round's boxes per split and DP work per cell): the chain
    # ends within a tenth of its limit (a round that ignored its splits' boxes passed a
    # 3M limit by a fifth here), and uses most of it

    s, sol, lam = weak121
    c = ChainRelaxation(s, lam, along=sol.trajectory, cell_rtol=2.5e-4)
    state = c.refine(0.99 * sol.aesr, target=1.003 * sol.aesr, work_limit=limit)
    assert state.reason == "work" and 0.8 * limit <= state.work <= 1.1 * limit
    assert state.value >= sol.aesr


def test_cells_bisect_the_power_alone_at_high_snr_and_bound_every_trajectory(weak121):
    # Bob and Eve close together and far from the route, xi0 70 dB: the first-order box
    # bound loses many times what the second-order one does, so every slot's cells bisect
    # the power alone; not on the slow weak link (xi0 50 dB), nor without a trajectory
    # to judge at, where the first-order bound decides. The bound covers the NLP's design
    # and trajectories around it, in either way of splitting

    s = Scenario.paper(**CLOSE58)
    sol = solve(s, backend="nlp", starts=2, workers=1)
    lam = design_lambda(s, sol.trajectory, lam_hi=lambda_ceiling(Slots.of(s)))
    c = ChainRelaxation(s, lam, along=sol.trajectory, cell_rtol=2.5e-4)
    assert c.cell_split == "power" and ChainRelaxation(s, lam).cell_split == "first"
    s121, sol121, lam121 = weak121
    assert ChainRelaxation(s121, lam121, along=sol121.trajectory).cell_split == "first"
    # the paper's T = 40 s: the power and the position both limit (a median ratio
    # between the two thresholds), so the smaller of the two bounds decides each split
    s40 = Scenario.paper(T=40, L=400)
    sol40 = solve(s40, backend="nlp", starts=2, workers=1)
    lam40 = design_lambda(s40, sol40.trajectory, lam_hi=lambda_ceiling(Slots.of(s40)))
    c40 = ChainRelaxation(s40, lam40, along=sol40.trajectory)
    assert MIXED_SPLIT_RATIO <= c40._power_ratio(sol40.trajectory) < POWER_SPLIT_RATIO
    assert c40.cell_split == "both"
    st40 = c40.refine(0.99 * sol40.aesr, target=1.003 * sol40.aesr, work_limit=1_000_000)
    rng40 = np.random.default_rng(40)
    around = [project_path(s40, sol40.trajectory + rng40.normal(0.0, scale, sol40.trajectory.shape))
              for scale in (0.1, 1.0, 5.0)]
    assert all(check_feasible(s40, q, np.zeros(s40.N)).ok for q in around)
    assert np.all(_lagrangian_values(s40, lam40, [sol40.trajectory, *around]) <= st40.value)
    st_ = c.refine(0.99 * sol.aesr, target=1.003 * sol.aesr, work_limit=3_000_000)
    assert st_.value >= sol.aesr and c.pruned > 0
    rng = np.random.default_rng(8)
    trajs = [sol.trajectory]
    for base in (sol.trajectory, st_.path):
        for scale in (0.1, 1.0, 5.0):
            q = project_path(s, base + rng.normal(0.0, scale, base.shape))
            assert check_feasible(s, q, np.zeros(s.N)).ok
            trajs.append(q)
    values = _lagrangian_values(s, lam, trajs)
    assert values[0] >= 0.999 * sol.aesr
    assert np.all(values <= st_.value)


@settings(max_examples=5)
@given(scenario=scenarios(), seed=st.integers(0, 2**31))
def test_chain_bound_is_above_random_feasible_designs(scenario, seed):
    rng = np.random.default_rng(seed)
    designs = list(random_designs(scenario, rng, 20))
    best = max(aesr(scenario, q, p) for q, p in designs)
    lam = float(rng.uniform(0.0, 2.0)) * scenario.xi0 / scenario.H**2
    chain = ChainRelaxation(scenario, lam)
    state = chain.refine(best, target=0.0, work_limit=400_000, max_cells=10_000)
    assert state.value >= best
    # without pruning (incumbent 0) the bound covers every design too
    free = ChainRelaxation(scenario, lam).refine(0.0, target=0.0, work_limit=250_000, max_cells=10_000)
    assert free.value >= best
    # with an incumbent below the best design and a target above it, the chain prunes
    # cells and makes slots idle within its share of the gap: the bound stays above
    # (cells in frames along a design, split as the scenario's power ratio asks)
    aimed = ChainRelaxation(scenario, lam, along=designs[0][0]).refine(0.9 * best, target=1.2 * best,
                                                                       work_limit=250_000, max_cells=10_000)
    assert aimed.value >= best


@pytest.mark.slow
def test_chain_tightens_the_turning_geometry():
    s = Scenario.paper(**TURN67)
    b = upper_bound(s)
    state = ChainRelaxation(s, b.lam).refine(0.408424, target=0.0, work_limit=3_200_000)
    assert 0.408424 <= state.value < b.value
