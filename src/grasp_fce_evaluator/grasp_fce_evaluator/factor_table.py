"""Reading factor tables for offline evaluation: CSV (header of leaf names, one
row per cluster) or JSON shaped like paper_table1.json. Every problem is a
FactorTableError naming the line (CSV) or field (JSON), never a traceback.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from grasp_fce_evaluator.model_config import canonical_leaf_name


class FactorTableError(ValueError):
    """A factor table is malformed; the message names the line or field."""


# Input limits (issue 12): a factor table is a few numbers per cluster, so anything far beyond
# these is a wrong or hostile file, refused with one line before it can exhaust memory or the stack.
MAX_TABLE_BYTES = 16 * 2**20
MAX_FIELD_CHARS = 1000  # a number or a cluster label
MAX_CLUSTERS = 100_000
MAX_JSON_DEPTH = 16  # paper_table1.json is 4 deep


def _json_depth(value: Any, limit: int) -> int:
    """Nesting depth of a parsed JSON value, counting no further than limit + 1."""
    if limit < 0 or not isinstance(value, dict | list):
        return 0
    children = value.values() if isinstance(value, dict) else value
    return 1 + max((_json_depth(c, limit - 1) for c in children), default=0)


@dataclass(frozen=True)
class FactorTable:
    """Absolute values (b x L, columns in model leaf order) and optional published relative values."""

    values: np.ndarray
    leaves: tuple[str, ...]
    labels: tuple[str, ...]
    published_relative: np.ndarray | None = None


def _number(text: Any, where: str) -> float:
    if isinstance(text, bool):
        raise FactorTableError(f"{where}: expected a number, got {text!r}")
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise FactorTableError(f"{where}: expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise FactorTableError(f"{where}: value {text!r} is not finite")
    return value


def _column_order(names: Sequence[str], leaves: Sequence[str], where: str) -> list[int]:
    canonical = [canonical_leaf_name(n.strip()) for n in names]
    unknown = [n for n in canonical if n not in leaves and n not in ("id", "label", "cluster")]
    if unknown:
        raise FactorTableError(f"{where}: unknown factor {unknown[0]!r} (model leaves: {' '.join(leaves)})")
    missing = [leaf for leaf in leaves if leaf not in canonical]
    if missing:
        raise FactorTableError(f"{where}: factor {missing[0]!r} is missing")
    duplicated = [n for n in canonical if canonical.count(n) > 1]
    if duplicated:
        raise FactorTableError(f"{where}: factor {duplicated[0]!r} appears twice")
    return [canonical.index(leaf) for leaf in leaves]


def read_csv_table(text: str, leaves: Sequence[str], source: str = "<csv>") -> FactorTable:
    """CSV with a header of leaf names (any order; optional id/label column)."""
    reader = csv.reader(io.StringIO(text))
    numbered = []
    try:
        for row in reader:
            if len(numbered) > MAX_CLUSTERS:
                raise FactorTableError(f"{source}: more than {MAX_CLUSTERS} rows")
            if long := next((c for c in row if len(c) > MAX_FIELD_CHARS), None):
                raise FactorTableError(
                    f"{source}, line {reader.line_num}: a field of {len(long)} characters (limit {MAX_FIELD_CHARS})"
                )
            if row and any(c.strip() for c in row):
                numbered.append((reader.line_num, row))
    except csv.Error as error:  # e.g. a field over the csv module's 131072 characters, a NUL byte
        raise FactorTableError(f"{source}, line {reader.line_num}: not readable as CSV ({error})") from None
    numbered = [(n, r) for n, r in numbered if not r[0].lstrip().startswith("#")]
    if not numbered:
        raise FactorTableError(f"{source}: file is empty")
    header_line, header = numbered[0]
    header = [h.strip() for h in header]
    columns = _column_order(header, leaves, f"{source}, line {header_line} (header)")
    label_col = next((i for i, h in enumerate(header) if h in ("id", "label", "cluster")), None)
    values, labels = [], []
    for line, row in numbered[1:]:
        if len(row) != len(header):
            raise FactorTableError(f"{source}, line {line}: {len(row)} fields, the header has {len(header)}")
        values.append([_number(row[c], f"{source}, line {line}, column {header[c]!r}") for c in columns])
        labels.append(row[label_col].strip() if label_col is not None else str(len(labels)))
    if not values:
        raise FactorTableError(f"{source}: no cluster rows after the header (line {header_line})")
    return FactorTable(np.array(values), tuple(leaves), tuple(labels))


def read_json_table(text: str, leaves: Sequence[str], source: str = "<json>") -> FactorTable:
    """JSON like paper_table1.json: {"clusters": [{"absolute": {leaf: value}, "relative": {...}}]}."""
    try:
        document = json.loads(text)
    except json.JSONDecodeError as error:
        raise FactorTableError(f"{source}: not valid JSON at line {error.lineno}, column {error.colno}") from None
    except RecursionError:
        raise FactorTableError(f"{source}: JSON nested deeper than {MAX_JSON_DEPTH} levels") from None
    if _json_depth(document, MAX_JSON_DEPTH) > MAX_JSON_DEPTH:
        raise FactorTableError(f"{source}: JSON nested deeper than {MAX_JSON_DEPTH} levels")
    if isinstance(document, list):
        document = {"clusters": document}
    if not isinstance(document, dict) or not isinstance(document.get("clusters"), list):
        raise FactorTableError(f"{source}: field 'clusters' (a list of clusters) is missing")
    clusters = document["clusters"]
    if not clusters:
        raise FactorTableError(f"{source}: field 'clusters' is empty")
    if len(clusters) > MAX_CLUSTERS:
        raise FactorTableError(f"{source}: {len(clusters)} clusters, more than {MAX_CLUSTERS}")
    values, relative, labels = [], [], []
    have_relative = True
    for index, cluster in enumerate(clusters):
        where = f"{source}: clusters[{index}]"
        if not isinstance(cluster, dict):
            raise FactorTableError(f"{where} is not an object")
        absolute = cluster.get("absolute", cluster.get("values"))
        if not isinstance(absolute, dict):
            raise FactorTableError(f"{where}.absolute is missing or not an object of factor values")
        canonical = {canonical_leaf_name(k): v for k, v in absolute.items()}
        _column_order(list(canonical), leaves, f"{where}.absolute")
        values.append([_number(canonical[leaf], f"{where}.absolute.{leaf}") for leaf in leaves])
        published = cluster.get("relative")
        if isinstance(published, dict):
            canonical_rel = {canonical_leaf_name(k): v for k, v in published.items()}
            _column_order(list(canonical_rel), leaves, f"{where}.relative")
            relative.append([_number(canonical_rel[leaf], f"{where}.relative.{leaf}") for leaf in leaves])
        else:
            have_relative = False
        labels.append(str(cluster.get("id", index)))
    return FactorTable(
        np.array(values), tuple(leaves), tuple(labels), np.array(relative) if have_relative else None
    )


def read_factor_table(path: str | os.PathLike[str], leaves: Sequence[str]) -> FactorTable:
    """Read a .csv or .json factor table (by extension; content sniffed otherwise)."""
    path = Path(path)
    try:
        if path.is_file() and path.stat().st_size > MAX_TABLE_BYTES:
            raise FactorTableError(
                f"{path}: {path.stat().st_size} bytes, more than a factor table's limit of {MAX_TABLE_BYTES}"
            )
        text = path.read_text(encoding="utf-8-sig")  # -sig: spreadsheets often start a CSV with a BOM
    except OSError as error:
        raise FactorTableError(f"cannot read {path}: {error.strerror}") from None
    except UnicodeDecodeError:
        raise FactorTableError(f"{path}: not a UTF-8 text file") from None
    is_json = path.suffix.lower() == ".json" or (path.suffix.lower() != ".csv" and text.lstrip()[:1] in "[{")
    if is_json:
        return read_json_table(text, leaves, str(path))
    return read_csv_table(text, leaves, str(path))
