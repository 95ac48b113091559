"""Hypothesis strategies for fuzzing JSON importers: random JSON and mutated valid documents."""

from __future__ import annotations

import copy
from typing import Callable

from hypothesis import strategies as st

ALPHABET = "abcxyz019 ./\\-_é\x00\n\"{}"
SCALARS = (st.none() | st.booleans() | st.integers() | st.floats()
           | st.text(alphabet=ALPHABET, max_size=12))
JSON_VALUES = st.recursive(
    SCALARS,
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.text(alphabet=ALPHABET, max_size=8), children, max_size=4),
    max_leaves=12)


def _pick_location(draw, document):
    """A random container inside the document and one of its keys (None when it is empty)."""
    node = document
    while True:
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        if not keys:
            return node, None
        key = draw(st.sampled_from(keys))
        child = node[key]
        if isinstance(child, (dict, list)) and child and draw(st.booleans()):
            node = child
            continue
        return node, key


def _mutate(draw, document, known_keys: tuple[str, ...]) -> None:
    """Delete, replace or add one value somewhere in the document."""
    node, key = _pick_location(draw, document)
    action = draw(st.sampled_from(["delete", "replace", "add"])) if key is not None else "add"
    if action == "delete":
        del node[key]
    elif action == "replace":
        node[key] = draw(JSON_VALUES)
    elif isinstance(node, dict):
        node[draw(st.sampled_from(known_keys) | st.text(alphabet=ALPHABET, max_size=8))] = \
            draw(JSON_VALUES)
    else:
        node.append(draw(JSON_VALUES))


def mutated_documents(valid: Callable[[], object], known_keys: tuple[str, ...]):
    """A strategy: `valid()` with one to three random deletions, replacements or additions.

    `known_keys` are keys the reader interprets, so that additions often hit one of them.
    """
    @st.composite
    def strategy(draw):
        document = copy.deepcopy(valid())
        for _ in range(draw(st.integers(1, 3))):
            _mutate(draw, document, known_keys)
        return document

    return strategy()


def fuzzed_documents(valid: Callable[[], object], known_keys: tuple[str, ...]):
    """Random JSON or a mutated valid document."""
    return JSON_VALUES | mutated_documents(valid, known_keys)
