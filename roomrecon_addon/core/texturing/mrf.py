"""View selection as a Markov random field over the face adjacency graph, solved in numpy.

E(l) = sum_f D_f(l_f) + lambda * sum_{(f, g)} [l_f != l_g]  (Potts), where each face may take
only its candidate labels. The solver is min-sum loopy belief propagation on sparse label
sets (exact on trees), followed by iterated conditional modes, which never raises the energy.
Faces without candidates take the label NONE (untextured) and drop out of the graph.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The label of a face that no view sees.
NONE = 0


@dataclass
class LabelProblem:
    """Candidate (face, label, cost) triples sorted by face, and the face adjacency edges."""

    face_count: int
    faces: np.ndarray
    labels: np.ndarray
    costs: np.ndarray
    edges: np.ndarray
    smoothness: float

    @classmethod
    def build(cls, face_count: int, faces, labels, costs, edges, smoothness: float
              ) -> "LabelProblem":
        """Sort the candidates by face; drop self-loops, duplicate edges and edges to faces
        without candidates."""
        faces, labels, costs = (np.asarray(a) for a in (faces, labels, costs))
        if np.any(labels == NONE):
            raise ValueError(f"label {NONE} is reserved for untextured faces")
        order = np.lexsort((labels, faces))
        edges = np.sort(np.asarray(edges, dtype=np.int64).reshape(-1, 2), axis=1)
        edges = np.unique(edges[edges[:, 0] != edges[:, 1]], axis=0)
        seen = np.zeros(face_count, bool)
        seen[faces] = True
        edges = edges[seen[edges[:, 0]] & seen[edges[:, 1]]]
        return cls(face_count, faces[order].astype(np.int64), labels[order].astype(np.int64),
                   costs[order].astype(np.float64), edges, float(smoothness))

    @property
    def offsets(self) -> np.ndarray:
        """Start of each face's candidates in the sorted arrays (face_count + 1 entries)."""
        return np.searchsorted(self.faces, np.arange(self.face_count + 1))


def energy(problem: LabelProblem, labelling: np.ndarray) -> float:
    """Data plus Potts smoothness energy of a labelling (one label per face)."""
    label_count = problem.labels.max(initial=0) + 1
    key = problem.faces * label_count + problem.labels
    seen = np.diff(problem.offsets) > 0
    faces = np.nonzero(seen)[0]
    wanted = faces * label_count + labelling[faces]
    position = np.clip(np.searchsorted(key, wanted), 0, max(len(key) - 1, 0))
    if len(faces) and not (key[position] == wanted).all():
        raise ValueError("the labelling uses a label that is not a candidate of its face")
    if np.any(labelling[~seen] != NONE):
        raise ValueError("faces without candidates must be labelled NONE")
    data = problem.costs[position].sum() if len(faces) else 0.0
    a, b = problem.edges.T
    return float(data + problem.smoothness * np.count_nonzero(labelling[a] != labelling[b]))


class _Messages:
    """Directed edges with a message over the receiving face's candidates, and the index of
    the same label among the sender's candidates (or -1)."""

    def __init__(self, problem: LabelProblem):
        offsets = problem.offsets
        sources = np.concatenate([problem.edges[:, 0], problem.edges[:, 1]])
        targets = np.concatenate([problem.edges[:, 1], problem.edges[:, 0]])
        count = len(problem.edges)
        self.reverse = np.concatenate([np.arange(count, 2 * count), np.arange(count)])
        sizes = offsets[targets + 1] - offsets[targets]
        self.starts = np.concatenate([[0], np.cumsum(sizes)])
        edge_of_entry = np.repeat(np.arange(len(targets)), sizes)
        local = np.arange(self.starts[-1]) - self.starts[edge_of_entry]
        self.pair = offsets[targets][edge_of_entry] + local
        self.edge = edge_of_entry
        self.source = sources
        label_count = problem.labels.max(initial=0) + 1
        key = problem.faces * label_count + problem.labels
        wanted = sources[edge_of_entry] * label_count + problem.labels[self.pair]
        position = np.clip(np.searchsorted(key, wanted), 0, max(len(key) - 1, 0))
        found = key[position] == wanted if len(key) else np.zeros(0, bool)
        # Entry of the reverse edge that carries the sender's own candidate label.
        reverse_start = self.starts[self.reverse[edge_of_entry]]
        self.sender_entry = np.where(found, reverse_start + position - offsets[sources][edge_of_entry], -1)
        self.values = np.zeros(self.starts[-1])


def _segment_min(values: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Minimum over each non-empty segment [starts[i], starts[i + 1])."""
    result = np.full(len(starts) - 1, np.inf)
    nonempty = starts[1:] > starts[:-1]
    if values.size:
        result[nonempty] = np.minimum.reduceat(values, starts[:-1][nonempty])
    return result


def _beliefs(problem: LabelProblem, messages: _Messages) -> np.ndarray:
    return problem.costs + np.bincount(messages.pair, weights=messages.values,
                                       minlength=len(problem.costs))


def _labels_from(problem: LabelProblem, scores: np.ndarray) -> np.ndarray:
    """Per face, the candidate label with the lowest score."""
    offsets = problem.offsets
    best = _segment_min(scores, offsets)
    is_best = scores <= best[problem.faces] + 1e-12
    first = np.full(problem.face_count, -1)
    positions = np.nonzero(is_best)[0]
    first[problem.faces[positions[::-1]]] = positions[::-1]
    return np.where(first >= 0, problem.labels[np.maximum(first, 0)] if len(problem.labels)
                    else NONE, NONE)


def solve_lbp(problem: LabelProblem, iterations: int = 40, damping: float = 0.5) -> np.ndarray:
    """Min-sum loopy belief propagation over the sparse label sets."""
    messages = _Messages(problem)
    if messages.values.size:
        for _ in range(iterations):
            beliefs = _beliefs(problem, messages)
            # h over each sender's candidates: its belief less what the receiver told it.
            outgoing = beliefs[messages.pair] - messages.values
            # outgoing is stored on edge g->f entries; h for f->g lives on the reverse edge.
            h_min = _segment_min(outgoing, messages.starts)[messages.reverse]
            same_label = np.where(messages.sender_entry >= 0,
                                  outgoing[np.maximum(messages.sender_entry, 0)], np.inf)
            new = np.minimum(same_label, h_min[messages.edge] + problem.smoothness)
            new -= _segment_min(new, messages.starts)[messages.edge]
            messages.values = damping * messages.values + (1 - damping) * new
    return _labels_from(problem, _beliefs(problem, messages))


def refine_icm(problem: LabelProblem, labelling: np.ndarray, sweeps: int = 10) -> np.ndarray:
    """Iterated conditional modes: faces, one colour class of the graph at a time, take the
    label that is cheapest given their neighbours. The energy never rises."""
    labelling = labelling.copy()
    colours = _greedy_colouring(problem)
    neighbours_a, neighbours_b = np.concatenate([problem.edges[:, 0], problem.edges[:, 1]]), \
        np.concatenate([problem.edges[:, 1], problem.edges[:, 0]])
    for _ in range(sweeps):
        changed = False
        for colour in range(colours.max(initial=-1) + 1):
            neighbour_labels = labelling[neighbours_b]
            pair_key = np.stack([neighbours_a, neighbour_labels], axis=1)
            mask = colours[problem.faces] == colour
            agree = _agreeing_neighbours(problem, pair_key)
            degree = np.bincount(neighbours_a, minlength=problem.face_count)
            local = problem.costs + problem.smoothness * (degree[problem.faces] - agree)
            local = np.where(mask, local, np.inf)
            proposal = _labels_from(problem, local)
            update = colours == colour
            changed |= bool(np.any(proposal[update] != labelling[update]))
            labelling[update] = proposal[update]
        if not changed:
            break
    return labelling


def _agreeing_neighbours(problem: LabelProblem, pair_key: np.ndarray) -> np.ndarray:
    """For each candidate (face, label): how many neighbours currently hold that label."""
    label_count = max(problem.labels.max(initial=0), pair_key[:, 1].max(initial=0)) + 1
    counts = np.bincount(pair_key[:, 0] * label_count + pair_key[:, 1],
                         minlength=problem.face_count * label_count)
    return counts[problem.faces * label_count + problem.labels]


def _greedy_colouring(problem: LabelProblem) -> np.ndarray:
    """A proper colouring of the face graph, so that one colour class can move at once."""
    colours = np.full(problem.face_count, -1)
    adjacency = [[] for _ in range(problem.face_count)]
    for a, b in problem.edges:
        adjacency[a].append(b)
        adjacency[b].append(a)
    for face in range(problem.face_count):
        taken = {colours[n] for n in adjacency[face]}
        colour = 0
        while colour in taken:
            colour += 1
        colours[face] = colour
    return colours


def select_views(problem: LabelProblem, iterations: int = 40) -> np.ndarray:
    """LBP then ICM: the labelling the texturing step uses."""
    return refine_icm(problem, solve_lbp(problem, iterations))
