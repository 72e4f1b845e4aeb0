"""Which clusters the closed-loop ceiling sorts and a line leaves on the belt, and why the line left them.

Why: the line's sorted share against the ceiling's says how far a method is from perfect
information, not what holds it back. Both run on the same worlds (same family, seed and batch:
the same cluster ids), so every cluster the ceiling sorts and the line leaves is a cluster lost
to the line; its left-on-belt reason and detail (batch_report.py) say where it was lost:
never seen with a stalk (perception), failed as pinned (what lay on it was not taken first or
never seen), a finger collision or too short a stalk (the perceived pose), refused as a pose
predicted to fail (the planner's score), and so on. Pure: reads BatchReport objects.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping

#: Categories, in the order they are printed.
GAP_CATEGORIES = (
    "never_seen",            # no target ever named it
    "pinned",                # its last grasp failed as FAILED_PINNED
    "finger_collision",      # ... as FAILED_FINGER_COLLISION
    "stalk_too_short",       # ... as FAILED_STALK_TOO_SHORT
    "other_failure",         # ... any other failure (e.g. FAILED_NOT_FOUND at an alternative pose)
    "predicted_to_fail",     # named, never grasped: its poses were refused as predicted to fail
    "refused_other",         # named, never grasped: refused otherwise (e.g. as another target's cluster)
    "not_taken",             # named, never grasped, no refusal recorded
    "unreachable",
    "budget_spent",
)

_FAILURES = {"FAILED_PINNED": "pinned", "FAILED_FINGER_COLLISION": "finger_collision",
             "FAILED_STALK_TOO_SHORT": "stalk_too_short"}


def classify(reason: str, detail: str) -> str:
    """One of GAP_CATEGORIES for a cluster left on the belt (`reason` of LEFT_REASONS, `detail` its report text)."""
    if reason in ("attempts_used", "failed"):
        last = detail.split("last: ", 1)[1] if "last: " in detail else ""
        return _FAILURES.get(last.split(":", 1)[0].strip(), "other_failure")
    if reason == "not_taken":
        if "last refusal:" not in detail:
            return "not_taken"
        return "predicted_to_fail" if "predicts the pose to fail" in detail else "refused_other"
    if reason in ("never_seen", "unreachable", "budget_spent"):
        return reason
    raise ValueError(f"ceiling gap: unknown left-on-belt reason {reason!r}")


def _details(report: object) -> dict[int, str]:
    out = {}
    for d in report.left_detail:
        head, _, text = d.partition(": ")
        if head.startswith("cluster ") and head[8:].isdigit():
            out[int(head[8:])] = text
    return out


def pinned_by(detail: str) -> list[int]:
    """The clusters a FAILED_PINNED detail names as resting on the cluster ("cluster(s) [3, 7] ...")."""
    last = detail.split("last: ", 1)[1] if "last: " in detail else ""
    if not last.startswith("FAILED_PINNED") or "cluster(s) [" not in last:
        return []
    inside = last.split("cluster(s) [", 1)[1].split("]", 1)[0]
    return [int(v) for v in inside.split(",") if v.strip().isdigit()]


def gap_to_ceiling(line: Iterable[object], ceiling: Iterable[object],
                   stalk_seen: Collection[tuple[int, int]] | None = None) -> dict[str, int]:
    """Per category, the clusters the ceiling sorted and the line left (batches matched by batch_id);
    "line_sorted_ceiling_left" counts the other way round. For the pinned ones, "pinned_under.R"
    counts what became of the clusters resting on them on the line: R is the category of such a
    cluster left on the belt (e.g. never_seen: the cluster on top was never offered), or "sorted".

    `stalk_seen` (the (batch, cluster) pairs whose stalk the line's camera showed in some frame of the
    batch, as a visible stalk): a never-seen cluster not among them is also counted under
    "never_seen.stalk_hidden", and a never-seen cluster on a pinned one as "never_seen_stalk_hidden"
    (perception had no stalk to find: only perfect information grasps it)."""
    out = dict.fromkeys(GAP_CATEGORIES, 0) | {"line_sorted_ceiling_left": 0}
    ceil: Mapping[int, object] = {r.batch_id: r for r in ceiling}
    for rep in line:
        other = ceil.get(rep.batch_id)
        if other is None:
            raise ValueError(f"ceiling gap: the ceiling has no batch {rep.batch_id}")
        details = _details(rep)
        for cid, reason in rep.left_ids.items():
            if cid in other.left_ids:
                continue
            category = classify(reason, details.get(cid, ""))
            out[category] += 1
            if category == "never_seen" and _hidden(stalk_seen, rep.batch_id, cid):
                out["never_seen.stalk_hidden"] = out.get("never_seen.stalk_hidden", 0) + 1
            if category == "pinned":
                for upper in pinned_by(details.get(cid, "")):
                    fate = (classify(rep.left_ids[upper], details.get(upper, "")) if upper in rep.left_ids
                            else "sorted")
                    if fate == "never_seen" and _hidden(stalk_seen, rep.batch_id, upper):
                        fate = "never_seen_stalk_hidden"
                    out[f"pinned_under.{fate}"] = out.get(f"pinned_under.{fate}", 0) + 1
        out["line_sorted_ceiling_left"] += sum(1 for cid in other.left_ids if cid not in rep.left_ids)
    return out


def _hidden(stalk_seen: Collection[tuple[int, int]] | None, batch: int, cid: int) -> bool:
    return stalk_seen is not None and (batch, cid) not in stalk_seen


def add(a: Mapping[str, int], b: Mapping[str, int]) -> dict[str, int]:
    return {k: int(a.get(k, 0)) + int(b.get(k, 0)) for k in dict.fromkeys([*a, *b])}
