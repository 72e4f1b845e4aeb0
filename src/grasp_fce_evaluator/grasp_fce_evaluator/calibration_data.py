"""The labelled frames fce_calibrate learns from: reading, checking and writing the data set.

A user of a sorting line has what the article had: people who judge priorities
on recorded frames (a reference order, the article's Table 6 setting), or the
line's own logged pick outcomes. One data set file (JSON) holds any number of
frames:

    {"format": "grasp_fce_calibration_set", "version": 1, "leaves": [...],
     "frames": [{"id": "position_constraints/1/0", "group": "seed1",
                 "clusters": [{"id": 3, "absolute": {"e21": 12.5, ...}}, ...],   # or "table": "f0.csv"
                 "reference_order": [3, 1, 2],                                    # optional
                 "outcomes": {"3": "success", "1": "damaged", "2": "failed"}}]}   # optional

`clusters` is the JSON form fce_evaluate reads; `table` names a CSV/JSON file
fce_evaluate reads (relative to the data set file; its `id` column gives the
cluster ids). `reference_order`: cluster ids, first grasp first, a permutation of
the frame's ids. `outcomes`: cluster id -> success / damaged / failed, what
/robot/pick_outcome reports when that cluster is picked first from the pile
shown (all clusters or only some, e.g. only the one the line picked). `group`
says which frames belong together (a batch seed, a recording day); the
cross-validation holds out whole groups.

Every problem is a DatasetError naming the file, the frame and the field.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from grasp_fce_evaluator.factor_table import FactorTableError, read_factor_table, read_json_table

DATASET_FORMAT = "grasp_fce_calibration_set"
DATASET_VERSION = 1
OUTCOMES = ("success", "damaged", "failed")


class DatasetError(ValueError):
    """A calibration data set is malformed or its labels contradict each other."""


@dataclass(frozen=True)
class LabelledFrame:
    """One frame: absolute factor values (rows = clusters, columns = model leaves) and its labels."""

    frame_id: str
    group: str
    labels: tuple[str, ...]                  # cluster ids (strings), one per row
    values: np.ndarray                       # (b, L) absolute values, model leaf order
    reference: tuple[int, ...] | None = None  # row indices, first grasp first
    outcomes: dict[int, str] = field(default_factory=dict)   # row index -> outcome

    @property
    def clean_rows(self) -> set[int]:
        """Rows labelled `success` (a pick that succeeds without damage)."""
        return {r for r, o in self.outcomes.items() if o == "success"}

    def order_labels(self, rows: Sequence[int]) -> list[str]:
        return [self.labels[int(r)] for r in rows]


def _frame(entry: Any, index: int, leaves: Sequence[str], source: str, base: Path) -> LabelledFrame:
    where = f"{source}: frames[{index}]"
    if not isinstance(entry, Mapping):
        raise DatasetError(f"{where} is not an object")
    frame_id = str(entry.get("id", index))
    where = f"{source}: frame {frame_id!r} (frames[{index}])"
    try:
        if "table" in entry:
            table = read_factor_table(base / str(entry["table"]), leaves)
        elif "clusters" in entry:
            table = read_json_table(json.dumps({"clusters": entry["clusters"]}), leaves, where)
        else:
            raise DatasetError(f"{where}: needs 'clusters' (factor values) or 'table' (a CSV/JSON file)")
    except FactorTableError as error:
        raise DatasetError(f"{where}: {error}") from None
    labels = tuple(str(x) for x in table.labels)
    repeated = sorted({x for x in labels if labels.count(x) > 1})
    if repeated:
        raise DatasetError(f"{where}: cluster id {repeated[0]!r} appears twice")
    row_of = {x: k for k, x in enumerate(labels)}
    reference = None
    if entry.get("reference_order") is not None:
        ref = entry["reference_order"]
        if not isinstance(ref, list):
            raise DatasetError(f"{where}.reference_order must be a list of cluster ids")
        ref = [str(x) for x in ref]
        unknown = [x for x in ref if x not in row_of]
        if unknown:
            raise DatasetError(f"{where}.reference_order names cluster {unknown[0]!r}, which is not in the frame "
                               f"(ids {list(labels)})")
        if len(set(ref)) != len(ref) or len(ref) != len(labels):
            raise DatasetError(f"{where}.reference_order {ref} is not a permutation of the frame's ids "
                               f"{list(labels)} (contradictory: a cluster twice or one missing)")
        reference = tuple(row_of[x] for x in ref)
    outcomes: dict[int, str] = {}
    raw = entry.get("outcomes") or {}
    if not isinstance(raw, Mapping):
        raise DatasetError(f"{where}.outcomes must map cluster ids to one of {list(OUTCOMES)}")
    for cid, outcome in raw.items():
        if str(cid) not in row_of:
            raise DatasetError(f"{where}.outcomes: cluster {str(cid)!r} is not in the frame (ids {list(labels)})")
        if outcome not in OUTCOMES:
            raise DatasetError(f"{where}.outcomes[{str(cid)!r}] = {outcome!r}; expected one of {list(OUTCOMES)}")
        outcomes[row_of[str(cid)]] = str(outcome)
    if reference is None and not outcomes:
        raise DatasetError(f"{where}: has neither 'reference_order' nor 'outcomes'")
    if reference is not None and outcomes:
        first = reference[0]
        if outcomes.get(first) == "failed" and any(o == "success" for o in outcomes.values()):
            raise DatasetError(f"{where}: contradictory labels: the reference order's first pick "
                               f"{labels[first]!r} is labelled failed while another pick succeeds")
    return LabelledFrame(frame_id, str(entry.get("group", source)), labels, table.values, reference, outcomes)


def parse_dataset(document: Any, leaves: Sequence[str], source: str = "<data set>",
                  base_dir: str | os.PathLike[str] = ".") -> list[LabelledFrame]:
    """Frames of one data-set document (already parsed JSON)."""
    if not isinstance(document, Mapping) or not isinstance(document.get("frames"), list):
        raise DatasetError(f"{source}: field 'frames' (a list of labelled frames) is missing")
    fmt = document.get("format", DATASET_FORMAT)
    if fmt != DATASET_FORMAT:
        raise DatasetError(f"{source}: format {fmt!r} is not {DATASET_FORMAT!r}")
    return [_frame(e, i, leaves, source, Path(base_dir)) for i, e in enumerate(document["frames"])]


def read_dataset(path: str | os.PathLike[str], leaves: Sequence[str]) -> list[LabelledFrame]:
    """Read and check one data-set file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise DatasetError(f"cannot read data set {path}: {error.strerror}") from None
    try:
        document = json.loads(text)
    except json.JSONDecodeError as error:
        raise DatasetError(f"{path}: not valid JSON at line {error.lineno}, column {error.colno}") from None
    return parse_dataset(document, leaves, str(path), path.parent)


def check_contradictions(frames: Sequence[LabelledFrame]) -> None:
    """Refuse repeated frame ids and identical factor tables that carry different labels."""
    seen_ids: dict[str, int] = {}
    by_table: dict[tuple[tuple[str, ...], bytes], LabelledFrame] = {}
    for k, f in enumerate(frames):
        if f.frame_id in seen_ids:
            raise DatasetError(f"frame id {f.frame_id!r} appears twice (frames {seen_ids[f.frame_id]} and {k})")
        seen_ids[f.frame_id] = k
        key = (f.labels, np.ascontiguousarray(f.values).tobytes())
        other = by_table.get(key)
        if other is None:
            by_table[key] = f
            continue
        if other.reference is not None and f.reference is not None and other.reference != f.reference:
            raise DatasetError(f"contradictory labels: frames {other.frame_id!r} and {f.frame_id!r} have the same "
                               f"factor table but different reference orders")
        for row, outcome in f.outcomes.items():
            if other.outcomes.get(row, outcome) != outcome:
                raise DatasetError(f"contradictory labels: frames {other.frame_id!r} and {f.frame_id!r} have the "
                                   f"same factor table but cluster {f.labels[row]!r} is {other.outcomes[row]} in "
                                   f"one and {outcome} in the other")


def frame_record(frame_id: str, group: str, ids: Sequence[Any], values: np.ndarray, leaves: Sequence[str],
                 reference: Sequence[Any] | None = None, outcomes: Mapping[Any, str] | None = None) -> dict[str, Any]:
    """One frame entry of a data set (for writers such as bench_prioritization --write-dataset)."""
    values = np.asarray(values, dtype=float)
    if values.shape != (len(ids), len(leaves)) or not np.all(np.isfinite(values)):
        raise DatasetError(f"frame {frame_id!r}: values must be a finite ({len(ids)}, {len(leaves)}) table")
    entry: dict[str, Any] = {
        "id": frame_id,
        "group": group,
        "clusters": [{"id": cid, "absolute": {leaf: float(v) for leaf, v in zip(leaves, row, strict=True)}}
                     for cid, row in zip(ids, values, strict=True)],
    }
    if reference is not None:
        entry["reference_order"] = list(reference)
    if outcomes:
        bad = [o for o in outcomes.values() if o not in OUTCOMES]
        if bad:
            raise DatasetError(f"frame {frame_id!r}: outcome {bad[0]!r} is not one of {list(OUTCOMES)}")
        entry["outcomes"] = {str(k): v for k, v in outcomes.items()}
    return entry


def write_dataset(path: str | os.PathLike[str], leaves: Sequence[str], frames: Sequence[Mapping[str, Any]],
                  source: str = "") -> None:
    """Write frames (frame_record entries) as one data-set file."""
    document = {"format": DATASET_FORMAT, "version": DATASET_VERSION, "source": source,
                "leaves": list(leaves), "frames": list(frames)}
    Path(path).write_text(json.dumps(document, indent=None, separators=(",", ":")) + "\n", encoding="utf-8")
