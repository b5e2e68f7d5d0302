"""Attribute docstrings of dataclass fields (parameter descriptions), without importing the
configuration tree: the bag player and the recorder describe their parameters with it, and
``glamr_core.config`` (which imports every stage's settings, torch and OpenCV with them) is
more than a second of start-up on a loaded 2-core machine."""

from __future__ import annotations

import dataclasses
import functools
import inspect
import itertools


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass's fields, whitespace-normalised."""
    return dict(_field_docs(cls))


@functools.cache
def _field_docs(cls: type) -> dict[str, str]:
    """:func:`field_docs`, read once per class (the source is parsed)."""
    import ast
    import textwrap

    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        out.update(_attributes_section(inspect.getdoc(klass) or ""))
        try:
            src = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(src).body[0].body  # type: ignore[attr-defined]
        for prev, node in itertools.pairwise(body):
            if (
                isinstance(prev, ast.AnnAssign)
                and isinstance(prev.target, ast.Name)
                and isinstance(node, ast.Expr)
                and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str)
            ):
                out[prev.target.id] = " ".join(node.value.value.split())
    return out


def _attributes_section(doc: str) -> dict[str, str]:
    """``name: text`` entries of a Google-style ``Attributes:`` section."""
    import re

    out: dict[str, str] = {}
    lines = doc.splitlines()
    try:
        i = next(k for k, ln in enumerate(lines) if ln.strip() == "Attributes:")
    except StopIteration:
        return out
    indent = None
    name = None
    for ln in lines[i + 1:]:
        if not ln.strip():
            continue
        lead = len(ln) - len(ln.lstrip())
        if indent is None:
            indent = lead
        if lead < indent:
            break
        m = re.match(r"(\w+)(?: \(.*?\))?: (.*)", ln.strip())
        if lead == indent and m:
            name = m.group(1)
            out[name] = m.group(2)
        elif name is not None:
            out[name] += " " + ln.strip()
    return {k: " ".join(v.split()) for k, v in out.items()}
