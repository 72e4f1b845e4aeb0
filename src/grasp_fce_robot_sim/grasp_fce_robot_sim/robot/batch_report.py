"""What a line operator reads after a batch: clusters sorted, damaged, left behind (and why), time.

Why one module: the sorting line (pure), the node (which sends it on /diagnostics), the
closed-loop ceiling and scripts/run_pipeline.py must count the same things the same way.
Counting rules (docs/robot.md, "Counts"):

- attempts are grasps executed (the fingers closed); refusals are counted apart, each
  distinct refusal once per batch (a target refused again in a later frame is not counted again);
- grasps are also counted by their outcome (PickResult name: SUCCESS, FAILED_PINNED, ...), so the
  operator sees where the failed grasps, and with them the line's time, went; and by outcome within
  a band of the planner's score of the grasped pose (SCORE_BANDS), which says how far the line can
  trust that score (docs/robot.md, "Outcomes by planner score");
- sorted = successful picks; damaged = distinct clusters that fell because of a pick;
- every cluster left on the belt has exactly one reason, the first that applies of
  LEFT_REASONS: its attempts were used up (the last failure is named), it failed and no
  frame offered it again at another pose or on a changed pile, every target for it
  was refused as unreachable, the per-batch budget ended the batch, it was named by a target
  but never taken, it was never named by any target ("never seen with a stalk");
- Eq 37 is checked once per evaluation (frame stamp -> targets arrival, measured);
- line time is belt transport + stop + resume of the batch, so sorted per minute includes
  the belt moves.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

#: Why a cluster stayed on the belt, in the order the first that applies is chosen.
LEFT_REASONS = ("attempts_used", "failed", "unreachable", "budget_spent", "not_taken", "never_seen")

#: Bands of the published planner score (grasp_fce_perception.grasp_planner: the tightest margin's
#: excess over its safety allowance, mm, capped at margin_cap_mm) of a grasped pose: below -5 (what
#: cycle.predicted_failure_margin_mm 5 calls a predicted failure), -5 to 0 (no pose keeps every
#: margin), 0 to 5 (acceptable, tight), 5 and above, and none (no score: the midpoint method, the ceiling).
SCORE_BANDS = ("below_-5", "-5_to_0", "0_to_5", "5_and_up", "none")


def score_band(score: float) -> str:
    """The SCORE_BANDS entry of a planner score (NaN or None: "none")."""
    if score is None or math.isnan(score):
        return "none"
    if score < -5.0:
        return "below_-5"
    if score < 0.0:
        return "-5_to_0"
    return "0_to_5" if score < 5.0 else "5_and_up"


LEFT_TEXT = {
    "attempts_used": "attempts used up",
    "failed": "failed, no retry offered",
    "unreachable": "unreachable",
    "budget_spent": "per-batch budget spent",
    "not_taken": "targeted but not taken",
    "never_seen": "never seen with a stalk",
}


@dataclass
class _ClusterRecord:
    seen: bool = False
    attempts: int = 0
    last_failure: str = ""
    unreachable: str = ""
    last_refusal: str = ""


@dataclass
class BatchLedger:
    """Per world cluster of one batch: named by a target, attempts, last failure, unreachable."""

    batch_id: int
    on_belt: int
    records: dict[int, _ClusterRecord] = field(default_factory=dict)
    sorted_ids: list[int] = field(default_factory=list)
    damaged_ids: set[int] = field(default_factory=set)
    attempts: int = 0
    refused: int = 0
    budget_spent: bool = False
    grasps: dict[str, int] = field(default_factory=dict)    # outcome (PickResult name) -> grasps
    grasps_by_score: dict[str, dict[str, int]] = field(default_factory=dict)   # SCORE_BANDS entry -> grasps

    def _rec(self, cid: int) -> _ClusterRecord:
        return self.records.setdefault(int(cid), _ClusterRecord())

    def seen(self, cid: int) -> None:
        if cid:
            self._rec(cid).seen = True

    def unreachable(self, cid: int, why: str) -> None:
        if cid:
            rec = self._rec(cid)
            rec.seen = True
            rec.unreachable = why

    def refusal(self, cid: int, why: str) -> None:
        """A target naming world cluster cid was refused (not as unreachable): named, with the reason
        a cluster left "targeted but not taken" reports (e.g. its pose predicted to fail)."""
        if cid:
            rec = self._rec(cid)
            rec.seen = True
            rec.last_refusal = why

    def attempted(self, cid: int, success: bool, failure: str = "", damaged: Iterable[int] = (),
                  result: str = "", score: float | None = None) -> None:
        """One grasp executed on world cluster cid (0: the fingers closed on no cluster). `result`: its
        outcome's name (default: SUCCESS, or the text before the first ':' of `failure`). `score`: the
        planner score of the grasped pose (None or NaN: none)."""
        self.attempts += 1
        name = result or ("SUCCESS" if success else failure.split(":", 1)[0].strip() or "FAILED")
        self.grasps[name] = self.grasps.get(name, 0) + 1
        band = self.grasps_by_score.setdefault(score_band(score), {})
        band[name] = band.get(name, 0) + 1
        self.damaged_ids.update(int(d) for d in damaged)
        if not cid:
            return
        rec = self._rec(cid)
        rec.seen = True
        rec.attempts += 1
        if success:
            self.sorted_ids.append(int(cid))
        else:
            rec.last_failure = failure

    def left_reasons(self, remaining: Iterable[int], max_attempts: int) -> dict[int, str]:
        """Reason per cluster still on the belt (one of LEFT_REASONS)."""
        out = {}
        for cid in sorted(int(c) for c in remaining):
            rec = self.records.get(cid, _ClusterRecord())
            if rec.attempts >= max_attempts:
                out[cid] = "attempts_used"
            elif rec.attempts:
                out[cid] = "failed"
            elif rec.unreachable and not rec.attempts:
                out[cid] = "unreachable"
            elif self.budget_spent:
                out[cid] = "budget_spent"
            elif rec.seen:
                out[cid] = "not_taken"
            else:
                out[cid] = "never_seen"
        return out

    def report(self, remaining: Iterable[int], max_attempts: int, eq37: Iterable[bool],
               pick_cycle_times: Iterable[float], line_time: float, resume_reason: str) -> BatchReport:
        reasons = self.left_reasons(remaining, max_attempts)
        left = {r: 0 for r in LEFT_REASONS}
        details = []
        for cid, r in reasons.items():
            left[r] += 1
            rec = self.records.get(cid, _ClusterRecord())
            extra = (f" ({rec.attempts} of {max_attempts}, last: {rec.last_failure})"
                     if r in ("attempts_used", "failed") and rec.last_failure
                     else f" ({rec.unreachable})" if r == "unreachable"
                     else f" (last refusal: {rec.last_refusal})" if r == "not_taken" and rec.last_refusal else "")
            details.append(f"cluster {cid}: {LEFT_TEXT[r]}{extra}")
        checks = list(eq37)
        cycles = list(pick_cycle_times)
        return BatchReport(self.batch_id, self.on_belt, len(self.sorted_ids), len(self.damaged_ids), self.attempts,
                           self.refused, left, tuple(details), len(checks), sum(bool(c) for c in checks),
                           float(sum(cycles)), float(line_time), resume_reason, dict(reasons), dict(self.grasps),
                           {b: dict(g) for b, g in self.grasps_by_score.items()})


@dataclass(frozen=True)
class BatchReport:
    """The counts of one batch (docs/robot.md, "Counts")."""

    batch_id: int
    on_belt: int
    sorted: int                       # successful picks
    damaged: int                      # distinct clusters that fell
    attempts: int                     # grasps executed
    refused: int                      # distinct refusals
    left: Mapping[str, int]           # reason -> clusters left on the belt
    left_detail: tuple[str, ...] = ()
    eq37_checked: int = 0
    eq37_held: int = 0
    pick_cycle_total: float = 0.0     # s, over all attempts
    line_time: float = 0.0            # s, transport + stop + resume
    resume_reason: str = ""
    left_ids: Mapping[int, str] = field(default_factory=dict)   # world cluster id -> its LEFT_REASONS entry
    grasps: Mapping[str, int] = field(default_factory=dict)     # outcome (PickResult name) -> grasps executed
    grasps_by_score: Mapping[str, Mapping[str, int]] = field(default_factory=dict)   # SCORE_BANDS entry -> grasps

    @property
    def left_on_belt(self) -> int:
        return sum(self.left.values())

    def summary(self) -> str:
        left = ", ".join(f"{LEFT_TEXT[r]} {n}" for r, n in self.left.items() if n) or "none"
        failed = failed_grasps_text(self.grasps)
        return (f"batch {self.batch_id}: {self.on_belt} on the belt, sorted {self.sorted}, damaged {self.damaged}, "
                f"attempts {self.attempts}{f' (failed: {failed})' if failed else ''}, refused {self.refused}; "
                f"left: {left}; Eq 37 held {self.eq37_held}/{self.eq37_checked}; line time {self.line_time:.1f} s")

    def to_values(self) -> dict[str, str]:
        """As /diagnostics key-values (strings); from_values reads them back."""
        out = {"batch_id": str(self.batch_id), "on_belt": str(self.on_belt), "sorted": str(self.sorted),
               "damaged": str(self.damaged), "attempts": str(self.attempts), "refused": str(self.refused),
               "eq37_checked": str(self.eq37_checked), "eq37_held": str(self.eq37_held),
               "pick_cycle_total_s": f"{self.pick_cycle_total:.6f}", "line_time_s": f"{self.line_time:.6f}",
               "resume_reason": self.resume_reason, "left_detail": "; ".join(self.left_detail),
               "left_clusters": ",".join(f"{cid}:{r}" for cid, r in sorted(self.left_ids.items()))}
        out.update({f"left.{r}": str(int(self.left.get(r, 0))) for r in LEFT_REASONS})
        out.update({f"grasps.{name}": str(int(n)) for name, n in sorted(self.grasps.items())})
        out.update({f"grasps_by_score.{band}.{name}": str(int(n)) for band, g in sorted(self.grasps_by_score.items())
                    for name, n in sorted(g.items())})
        return out

    @classmethod
    def from_values(cls, values: Mapping[str, str]) -> BatchReport:
        """Inverse of to_values; a missing or malformed key raises ValueError naming it."""
        def num(key: str, kind: type) -> float | int:
            try:
                return kind(values[key])
            except (KeyError, ValueError):
                raise ValueError(f"batch report: key {key!r} missing or not a {kind.__name__}: "
                                 f"{values.get(key)!r}") from None
        left = {r: int(num(f"left.{r}", int)) for r in LEFT_REASONS}
        detail = tuple(d for d in values.get("left_detail", "").split("; ") if d)
        left_ids = {}
        for item in (i for i in values.get("left_clusters", "").split(",") if i):
            cid, _, reason = item.partition(":")
            if not cid.strip().isdigit() or reason not in LEFT_REASONS:
                raise ValueError(f"batch report: key 'left_clusters' has {item!r}, expected id:reason with a reason "
                                 f"of {', '.join(LEFT_REASONS)}")
            left_ids[int(cid)] = reason
        grasps = {key.split(".", 1)[1]: int(num(key, int)) for key in values if key.startswith("grasps.")}
        by_score: dict[str, dict[str, int]] = {}
        for key in (k for k in values if k.startswith("grasps_by_score.")):
            band, _, name = key.split(".", 1)[1].partition(".")
            if band not in SCORE_BANDS or not name:
                raise ValueError(f"batch report: key {key!r} is not grasps_by_score.<band>.<outcome> with a band "
                                 f"of {', '.join(SCORE_BANDS)}")
            by_score.setdefault(band, {})[name] = int(num(key, int))
        return cls(int(num("batch_id", int)), int(num("on_belt", int)), int(num("sorted", int)),
                   int(num("damaged", int)), int(num("attempts", int)), int(num("refused", int)), left, detail,
                   int(num("eq37_checked", int)), int(num("eq37_held", int)), float(num("pick_cycle_total_s", float)),
                   float(num("line_time_s", float)), values.get("resume_reason", ""), left_ids, grasps, by_score)


def aggregate(reports: Iterable[BatchReport]) -> dict:
    """Totals over batches, with the keys scripts/main.sh --json prints per method."""
    reps = list(reports)
    on_belt = sum(r.on_belt for r in reps)
    sorted_ = sum(r.sorted for r in reps)
    attempts = sum(r.attempts for r in reps)
    checked = sum(r.eq37_checked for r in reps)
    line_time = sum(r.line_time for r in reps)
    left = {reason: sum(r.left.get(reason, 0) for r in reps) for reason in LEFT_REASONS}
    grasps: dict[str, int] = {}
    by_score: dict[str, dict[str, int]] = {}
    for r in reps:
        _add_counts(grasps, r.grasps)
        for band, g in r.grasps_by_score.items():
            _add_counts(by_score.setdefault(band, {}), g)
    return {
        "batches": len(reps),
        "on_belt": on_belt,
        "sorted": sorted_,
        "damaged": sum(r.damaged for r in reps),
        "attempts": attempts,
        "successes": sorted_,
        "refused": sum(r.refused for r in reps),
        "left_on_belt": left,
        "eq37_held": (sum(r.eq37_held for r in reps) / checked) if checked else None,
        "pick_cycle_s": (sum(r.pick_cycle_total for r in reps) / attempts) if attempts else None,
        "sorted_per_min": (60.0 * sorted_ / line_time) if line_time > 0 else None,
        "sorted_share": (sorted_ / on_belt) if on_belt else None,
        "success_per_attempt": (sorted_ / attempts) if attempts else None,
        "grasp_outcomes": dict(sorted(grasps.items())),
        "grasp_outcomes_by_plan_score": {b: dict(sorted(by_score[b].items())) for b in SCORE_BANDS if b in by_score},
    }


def _add_counts(into: dict[str, int], counts: Mapping[str, int]) -> None:
    """Adds `counts` (outcome name -> grasps) into `into`, in place."""
    for name, n in counts.items():
        into[name] = into.get(name, 0) + int(n)


def failed_grasps_text(grasps: Mapping[str, int]) -> str:
    """The failed grasps by outcome, most first ("pinned 3, finger_collision 1"); "" when none failed."""
    failed = sorted(((n, name) for name, n in grasps.items() if name != "SUCCESS" and n), key=lambda x: (-x[0], x[1]))
    return ", ".join(f"{name.removeprefix('FAILED_').lower()} {n}" for n, name in failed)


__all__ = ["LEFT_REASONS", "LEFT_TEXT", "SCORE_BANDS", "BatchLedger", "BatchReport", "aggregate",
           "failed_grasps_text", "score_band"]
