"""The MRF view selection reaches known optima and scales."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from roomrecon_addon.core.texturing.mrf import NONE, LabelProblem, energy, select_views, solve_lbp


def random_problem(rng, face_count, edges, labels=4, density=0.7, smoothness=0.3):
    faces, chosen, costs = [], [], []
    for face in range(face_count):
        available = [l for l in range(1, labels + 1) if rng.random() < density] or [1]
        for label in available:
            faces.append(face)
            chosen.append(label)
            costs.append(rng.random())
    return LabelProblem.build(face_count, faces, chosen, costs, edges, smoothness)


def brute_force(problem):
    options = [problem.labels[problem.faces == f].tolist() for f in range(problem.face_count)]
    best = min(itertools.product(*options), key=lambda l: energy(problem, np.array(l)))
    return energy(problem, np.array(best))


@pytest.mark.parametrize("seed", range(5))
def test_belief_propagation_is_exact_on_trees(seed):
    rng = np.random.default_rng(seed)
    count = 9
    parents = [rng.integers(0, child) for child in range(1, count)]
    edges = [(p, c) for c, p in enumerate(parents, start=1)]
    problem = random_problem(rng, count, edges)
    assert energy(problem, solve_lbp(problem, iterations=30, damping=0.0)) == \
        pytest.approx(brute_force(problem))


@pytest.mark.parametrize("seed", range(5))
def test_lbp_with_icm_reaches_the_optimum_of_small_grids(seed):
    rng = np.random.default_rng(seed)
    side = 3
    edges = [(r * side + c, r * side + c + 1) for r in range(side) for c in range(side - 1)]
    edges += [(r * side + c, (r + 1) * side + c) for r in range(side - 1) for c in range(side)]
    problem = random_problem(rng, side * side, edges, labels=3)
    assert energy(problem, select_views(problem)) == pytest.approx(brute_force(problem),
                                                                   abs=1e-9)


def test_strong_smoothness_gives_one_label_per_connected_region():
    edges = [(i, i + 1) for i in range(9)]
    faces = np.repeat(np.arange(10), 2)
    labels = np.tile([1, 2], 10)
    costs = np.where(labels == 1, 0.4, 0.5) + np.where(np.arange(20) == 7, -0.3, 0)
    problem = LabelProblem.build(10, faces, labels, costs, edges, smoothness=5.0)
    assert set(select_views(problem)) == {1}


def test_faces_that_no_view_sees_are_untextured():
    problem = LabelProblem.build(3, [0, 2], [1, 2], [0.1, 0.2], [(0, 1), (1, 2)], 1.0)
    labelling = select_views(problem)
    assert labelling.tolist() == [1, NONE, 2]
    assert energy(problem, labelling) == pytest.approx(0.3)


def test_icm_never_raises_the_energy():
    from roomrecon_addon.core.texturing.mrf import refine_icm

    rng = np.random.default_rng(7)
    edges = [(i, j) for i in range(60) for j in rng.integers(0, 60, 2) if i != j]
    problem = random_problem(rng, 60, edges, labels=6)
    start = solve_lbp(problem, iterations=3)
    assert energy(problem, refine_icm(problem, start)) <= energy(problem, start) + 1e-9
