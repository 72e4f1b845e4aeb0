"""Judgements that predict good picks: fit the comparison matrices of a tree from labelled frames.

Why this works: under the default operator M(., +) with triangular membership the
FCE's score of a cluster is sum_l v_l u_l, the global leaf weights v (Eq 11-13)
times the effect-adjusted relative factors u (Eq 4-5, docs/fce.md decision 7-8),
and the order sorts by that score. So the judgements decide the order only
through the local weights of every subtree. We fit those local weights:

- parametrisation: per subtree w_local = softmax(theta), theta_c in [0, ln r]
  (r = max_ratio, 9 for Saaty's scale: no two siblings further apart than 9:1),
  v_leaf = product of the local weights on its path (Eq 13); any weight
  distribution over the leaves the tree allows is reachable;
- objective `reference` (people's priorities): the Plackett-Luce likelihood of the
  reference order, P = prod_k exp(t s_(k)) / sum_{j >= k} exp(t s_(j)), the
  sequential "first pick, then the next among the rest" that Eq 34-35 score;
- objective `outcomes` (logged pick outcomes): logistic regression of
  "success without damage" on t (s - c) over the labelled clusters (damaged and
  failed are both 0), also usable when only the picked cluster is labelled;
- objective `first_pick` (outcomes of every cluster of a frame): the conditional
  logit P(the first pick is clean) = sum_clean exp(t s) / sum_labelled exp(t s),
  the closed loop's first-pick safety made smooth;
- `both`: reference + first_pick (what bench_prioritization scores: AP and
  first-pick safety); `auto`: reference when every frame has one, else outcomes;
- an L2 pull of the centred log-weights towards the prior judgements (the input
  file), `regularisation` x frames: with few frames the people's judgements stay;
- L-BFGS-B with the analytic gradient (t and c are fitted too).

The existing FCE's weights are fitted the same way on its own features (fixed
ranges mapped to [0, 1]); its ranges are fitted first from the same frames
(per-leaf quantiles of the absolute values), so both methods meet the data on
equal terms. The local weights then become reciprocal matrices a_ij = w_i / w_j,
snapped to Saaty's 1-9 scale (the nearest bracketing scale values, the
combination whose weights stay closest to the fitted ones AND pass the
configured consistency rule) or kept continuous. Pure module (numpy, scipy).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize
from scipy.special import expit

from grasp_fce_evaluator.ahp import local_weights
from grasp_fce_evaluator.calibration_data import LabelledFrame
from grasp_fce_evaluator.consistency import ConsistencyReport
from grasp_fce_evaluator.hierarchy import HierarchyModel
from grasp_fce_evaluator.model_config import BaselineModel

OBJECTIVES = ("auto", "reference", "outcomes", "first_pick", "both")
SCALES = ("saaty", "continuous")
#: Saaty's fundamental scale with reciprocals, ascending.
SAATY_VALUES = np.array([1.0 / k for k in range(9, 1, -1)] + [float(k) for k in range(1, 10)])
BASELINE_ROOT = "criteria"
MAX_SNAP_PAIRS = 10   # up to 2^10 snapping combinations are searched exhaustively (n <= 5)


class CalibrationError(ValueError):
    """Calibration cannot run on this data (too few frames, nothing to learn, no consistent matrix)."""


@dataclass(frozen=True)
class CalibrationOptions:
    """How the judgements are fitted and written (CLI options of fce_calibrate)."""

    objective: str = "auto"
    scale: str = "saaty"
    max_ratio: float = 9.0
    regularisation: float = 0.02
    range_quantile: float = 0.0
    min_frames: int = 10
    max_iterations: int = 500

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise CalibrationError(f"objective {self.objective!r} is not one of {list(OBJECTIVES)}")
        if self.scale not in SCALES:
            raise CalibrationError(f"scale {self.scale!r} is not one of {list(SCALES)}")
        if not 1.0 < self.max_ratio <= 1e6:
            raise CalibrationError(f"max_ratio must be in (1, 1e6], got {self.max_ratio}")
        if self.scale == "saaty" and self.max_ratio > 9.0:
            raise CalibrationError(f"max_ratio {self.max_ratio:g} is beyond Saaty's scale (9); use scale continuous")
        if not 0.0 <= self.regularisation <= 1e3:
            raise CalibrationError(f"regularisation must be in [0, 1000], got {self.regularisation}")
        if not 0.0 <= self.range_quantile < 0.5:
            raise CalibrationError(f"range_quantile must be in [0, 0.5), got {self.range_quantile}")
        if self.min_frames < 1:
            raise CalibrationError(f"min_frames must be >= 1, got {self.min_frames}")


@dataclass(frozen=True)
class WeightTree:
    """Which weights multiply into which leaf weight: node -> children (leaves are the model's leaves)."""

    root: str
    children: dict[str, tuple[str, ...]]
    leaves: tuple[str, ...]

    def leaves_under(self, name: str) -> np.ndarray:
        """Mask over self.leaves of the leaves below (or equal to) `name`."""
        below, stack = set(), [name]
        while stack:
            node = stack.pop()
            if node in self.children:
                stack.extend(self.children[node])
            else:
                below.add(node)
        return np.array([leaf in below for leaf in self.leaves])

    def top_down(self) -> list[str]:
        order, queue = [], [self.root]
        while queue:
            node = queue.pop(0)
            if node in self.children:
                order.append(node)
                queue.extend(self.children[node])
        return order


def improved_tree(model: HierarchyModel) -> WeightTree:
    return WeightTree(model.root, {n: tuple(s.children) for n, s in model.subtrees.items()}, tuple(model.leaves))


def baseline_tree(baseline: BaselineModel, leaves: Sequence[str]) -> WeightTree:
    children = {BASELINE_ROOT: tuple(baseline.criteria)}
    children.update({c: tuple(members) for c, (members, _, _) in baseline.schemes.items()})
    return WeightTree(BASELINE_ROOT, children, tuple(leaves))


@dataclass(frozen=True)
class FitData:
    """One method's features of a set of frames, padded for vectorised objectives."""

    features: list[np.ndarray]            # per frame (b, L) desirability u
    references: list[np.ndarray | None]   # per frame row order or None
    outcome_rows: list[np.ndarray]        # per frame labelled rows
    outcome_labels: list[np.ndarray]      # per frame 1 = success, 0 = damaged / failed


def fit_data(frames: Sequence[LabelledFrame], features: Callable[[np.ndarray], np.ndarray]) -> FitData:
    feats = [np.asarray(features(f.values), dtype=float) for f in frames]
    refs = [np.asarray(f.reference, dtype=int) if f.reference is not None else None for f in frames]
    rows = [np.array(sorted(f.outcomes), dtype=int) for f in frames]
    labels = [np.array([f.outcomes[r] == "success" for r in sorted(f.outcomes)], dtype=float) for f in frames]
    return FitData(feats, refs, rows, labels)


def resolve_objective(objective: str, frames: Sequence[LabelledFrame]) -> str:
    """`auto`: reference when every frame carries one, else outcomes. Refuses an objective the data lacks."""
    has_ref = sum(f.reference is not None and len(f.labels) > 1 for f in frames)
    has_out = sum(bool(f.outcomes) for f in frames)
    if objective == "auto":
        objective = "reference" if has_ref == len(frames) else "outcomes"
    if objective in ("reference", "both") and has_ref == 0:
        raise CalibrationError("objective 'reference' needs frames with a reference_order of 2 or more clusters")
    if objective in ("outcomes", "first_pick", "both"):
        labels = [o for f in frames for o in f.outcomes.values()]
        if has_out == 0 or len(set(o == "success" for o in labels)) < 2:
            raise CalibrationError("objective 'outcomes' needs both successful and unsuccessful (damaged / failed) "
                                   "picks among the labelled clusters")
    return objective


def check_enough(frames: Sequence[LabelledFrame], objective: str, min_frames: int) -> None:
    """Too few informative frames: refuse (a fit on a handful of frames only memorises them)."""
    if objective == "reference":
        useful = sum(f.reference is not None and len(f.labels) > 1 for f in frames)
        what = "frames with a reference order of 2 or more clusters"
    elif objective == "outcomes":
        useful = sum(bool(f.outcomes) for f in frames)
        what = "frames with pick outcomes"
    else:
        useful = sum((f.reference is not None and len(f.labels) > 1) or bool(f.outcomes) for f in frames)
        what = "labelled frames"
    if useful < min_frames:
        raise CalibrationError(f"too few frames: {useful} {what}, at least {min_frames} needed (min_frames)")


class _Objective:
    """Loss and gradient in the parameters (theta of every node with 2+ children, log t, c)."""

    def __init__(self, tree: WeightTree, data: FitData, objective: str, prior: Mapping[str, np.ndarray],
                 regularisation: float, max_ratio: float) -> None:
        self.tree = tree
        self.nodes = [n for n in tree.top_down() if len(tree.children[n]) > 1]
        self.slices, start = {}, 0
        for n in self.nodes:
            k = len(tree.children[n])
            self.slices[n] = slice(start, start + k)
            start += k
        self.n_theta = start
        self.masks = {n: np.stack([tree.leaves_under(c) for c in tree.children[n]]) for n in tree.children}
        self.log_r = float(np.log(max_ratio))
        self.objective = objective
        self.regularisation = regularisation
        self.prior_theta = np.concatenate([self._theta_of(prior[n]) for n in self.nodes]) if self.nodes \
            else np.zeros(0)
        self._prepare(data)

    def _theta_of(self, weights: np.ndarray) -> np.ndarray:
        logs = np.log(np.maximum(np.asarray(weights, dtype=float), 1e-300))
        return np.clip(logs - logs.max() + self.log_r, 0.0, self.log_r)

    def _prepare(self, data: FitData) -> None:
        n_leaves = len(self.tree.leaves)
        refs = [(x[r], r.size) for x, r in zip(data.features, data.references, strict=True)
                if r is not None and r.size > 1]
        self.n_ref = len(refs)
        width = max((b for _, b in refs), default=1)
        self.ref_x = np.zeros((self.n_ref, width, n_leaves))
        self.ref_mask = np.zeros((self.n_ref, width), dtype=bool)
        for k, (x, b) in enumerate(refs):
            self.ref_x[k, :b] = x
            self.ref_mask[k, :b] = True
        # suffix pairs: position k's softmax runs over positions j >= k
        self.suffix = np.triu(np.ones((width, width), dtype=bool))[None] & self.ref_mask[:, None, :] \
            & self.ref_mask[:, :, None]
        xs = [x[r] for x, r in zip(data.features, data.outcome_rows, strict=True) if r.size]
        self.out_x = np.concatenate(xs) if xs else np.zeros((0, n_leaves))
        ys = [y for y, r in zip(data.outcome_labels, data.outcome_rows, strict=True) if r.size]
        self.out_y = np.concatenate(ys) if ys else np.zeros(0)
        self.n_frames = max(1, len(data.features))
        # first pick: frames with a clean and an unclean labelled cluster, padded (F, B)
        fp = [(x[r], y) for x, r, y in zip(data.features, data.outcome_rows, data.outcome_labels, strict=True)
              if r.size and 0 < y.sum() < y.size]
        self.n_fp = len(fp)
        width = max((y.size for _, y in fp), default=1)
        self.fp_x = np.zeros((self.n_fp, width, n_leaves))
        self.fp_mask = np.zeros((self.n_fp, width), dtype=bool)
        self.fp_clean = np.zeros((self.n_fp, width), dtype=bool)
        for k, (x, y) in enumerate(fp):
            self.fp_x[k, :y.size] = x
            self.fp_mask[k, :y.size] = True
            self.fp_clean[k, :y.size] = y > 0.5

    def local(self, params: np.ndarray) -> dict[str, np.ndarray]:
        out = {}
        for n, kids in self.tree.children.items():
            if n in self.slices:
                th = params[self.slices[n]]
                e = np.exp(th - th.max())
                out[n] = e / e.sum()
            else:
                out[n] = np.ones(len(kids))
        return out

    def leaf_weights(self, local: Mapping[str, np.ndarray]) -> np.ndarray:
        w = np.ones(len(self.tree.leaves))
        for n in self.tree.children:
            w *= (local[n][:, None] * self.masks[n]).sum(axis=0) + ~self.masks[n].any(axis=0)
        return w

    def __call__(self, params: np.ndarray) -> tuple[float, np.ndarray]:
        local = self.local(params)
        w = self.leaf_weights(local)
        log_t, c = params[self.n_theta], params[self.n_theta + 1]
        t = float(np.exp(log_t))
        loss, g_w, g_logt, g_c = 0.0, np.zeros_like(w), 0.0, 0.0
        if self.objective in ("reference", "both") and self.n_ref:
            s = self.ref_x @ w                                  # (F, B), positions in reference order
            z = np.where(self.ref_mask, t * s, -np.inf)
            # lse_k = log sum_{j >= k} exp(z_j): the normaliser of position k (stable suffix log-sum-exp)
            with np.errstate(invalid="ignore"):
                lse = np.logaddexp.accumulate(z[:, ::-1], axis=1)[:, ::-1]
            loss_ref = np.where(self.ref_mask, lse - np.where(self.ref_mask, z, 0.0), 0.0).sum()
            # d/dz_j = -1 + sum_{k <= j} exp(z_j - lse_k)
            diff = np.where(self.suffix, z[:, None, :] - np.where(self.ref_mask, lse, 0.0)[:, :, None], -np.inf)
            dz = np.where(self.ref_mask, -1.0 + np.exp(diff).sum(axis=1), 0.0)
            scale = 1.0 / self.n_ref
            loss += loss_ref * scale
            ds = dz * t * scale
            g_w += np.einsum("fb,fbl->l", ds, self.ref_x)
            g_logt += float((dz * np.where(self.ref_mask, t * s, 0.0)).sum() * scale)
        if self.objective in ("outcomes", "both") and self.out_y.size:
            s = self.out_x @ w
            a = t * (s - c)
            p = expit(a)
            y = self.out_y
            scale = 1.0 / y.size
            loss += float((np.logaddexp(0.0, a) - y * a).sum() * scale)
            da = (p - y) * scale
            g_w += self.out_x.T @ (da * t)
            g_logt += float((da * a).sum())
            g_c += float(-(da * t).sum())
        if self.objective in ("first_pick", "both") and self.n_fp:
            s = self.fp_x @ w
            z = np.where(self.fp_mask, t * s, -np.inf)
            zc = np.where(self.fp_clean, z, -np.inf)
            lse_all = np.logaddexp.reduce(z, axis=1)
            lse_clean = np.logaddexp.reduce(zc, axis=1)
            scale = 1.0 / self.n_fp
            loss += float((lse_all - lse_clean).sum() * scale)
            dz = (np.exp(z - lse_all[:, None]) - np.exp(zc - lse_clean[:, None])) * scale
            g_w += np.einsum("fb,fbl->l", dz * t, self.fp_x)
            g_logt += float((dz * np.where(self.fp_mask, t * s, 0.0)).sum())
        # chain rule to theta: d v_l / d theta_{n,c} = v_l ([l under c] - w_{n,c}) for l under n
        gv = g_w * w
        g_theta = np.zeros(self.n_theta)
        for n in self.nodes:
            h = self.masks[n] @ gv
            g_theta[self.slices[n]] = h - local[n] * h.sum()
        lam = self.regularisation
        if lam > 0 and self.n_theta:
            th = params[: self.n_theta]
            diff = np.zeros(self.n_theta)
            for n in self.nodes:
                sl = self.slices[n]
                d = (th[sl] - th[sl].mean()) - (self.prior_theta[sl] - self.prior_theta[sl].mean())
                diff[sl] = d
            loss += lam * float((diff ** 2).sum())
            g_theta += 2.0 * lam * diff   # centring is a projection: its gradient is the centred diff
        return loss, np.concatenate([g_theta, [g_logt, g_c]])


@dataclass
class FitResult:
    """Fitted local weights per node (children order), leaf weights, the final loss and iterations."""

    local: dict[str, np.ndarray]
    leaf_weights: np.ndarray
    loss: float
    iterations: int
    scale: float
    converged: bool


def fit_local_weights(tree: WeightTree, data: FitData, objective: str, prior: Mapping[str, np.ndarray],
                      options: CalibrationOptions) -> FitResult:
    """Maximise the objective's likelihood over the tree's local weights (L-BFGS-B, analytic gradient)."""
    obj = _Objective(tree, data, objective, prior, options.regularisation, options.max_ratio)
    x0 = np.concatenate([obj.prior_theta, [np.log(10.0), 0.5]])
    bounds = [(0.0, obj.log_r)] * obj.n_theta + [(np.log(1e-2), np.log(1e4)), (-5.0, 5.0)]
    res = minimize(obj, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                   options={"maxiter": options.max_iterations})
    local = obj.local(res.x)
    return FitResult(local, obj.leaf_weights(local), float(res.fun), int(res.nit),
                     float(np.exp(res.x[obj.n_theta])), bool(res.success))


def loss_and_gradient(tree: WeightTree, data: FitData, objective: str, prior: Mapping[str, np.ndarray],
                      options: CalibrationOptions) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
    """The objective as a function of the parameter vector (for gradient tests)."""
    return _Objective(tree, data, objective, prior, options.regularisation, options.max_ratio)


def fitted_ranges(frames: Sequence[LabelledFrame], prepare: Callable[[np.ndarray], np.ndarray],
                  quantile: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The existing FCE's fixed ranges from the data: per-leaf quantile q and 1 - q of the absolute values
    (min / max for q = 0); a leaf that never varies gets +-0.5 around its value."""
    values = np.concatenate([prepare(f.values) for f in frames])
    low = np.quantile(values, quantile, axis=0)
    high = np.quantile(values, 1.0 - quantile, axis=0)
    flat = ~(high > low)
    low = np.where(flat, low - 0.5, low)
    high = np.where(flat, high + 0.5, high)
    return low, high


def _candidates(ratio: float, scale: str) -> list[float]:
    if scale == "continuous":
        return [float(f"{ratio:.6g}")]
    if ratio <= SAATY_VALUES[0]:
        return [float(SAATY_VALUES[0])]
    if ratio >= SAATY_VALUES[-1]:
        return [float(SAATY_VALUES[-1])]
    k = int(np.searchsorted(SAATY_VALUES, ratio))
    lo, hi = float(SAATY_VALUES[k - 1]), float(SAATY_VALUES[k])
    if np.isclose(ratio, lo) or np.isclose(ratio, hi):
        return [lo if np.isclose(ratio, lo) else hi]
    # nearest in log first
    return [lo, hi] if np.log(ratio / lo) <= np.log(hi / ratio) else [hi, lo]


def judgement_matrix(weights: np.ndarray, scale: str, weight_method: str,
                     check: Callable[[np.ndarray], ConsistencyReport], name: str = "") -> tuple[np.ndarray,
                                                                                             ConsistencyReport]:
    """Reciprocal matrix a_ij ~ w_i / w_j on the scale, passing `check` (the configured consistency rule).

    Saaty: every upper entry is one of the two scale values bracketing w_i / w_j; among those combinations
    (all of them for up to MAX_SNAP_PAIRS pairs, else the nearest only), the one whose weights (by
    `weight_method`) stay closest (max |log w' - log w|) to the fitted ones and that passes `check`."""
    w = np.asarray(weights, dtype=float)
    n = w.size
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    options = [_candidates(w[i] / w[j], scale) for i, j in pairs]
    if len(pairs) > MAX_SNAP_PAIRS:
        options = [o[:1] for o in options]
    combos = list(itertools.product(*options)) if pairs else [()]
    mats = np.ones((len(combos), n, n))
    for k, combo in enumerate(combos):
        for (i, j), a in zip(pairs, combo, strict=True):
            mats[k, i, j] = a
            mats[k, j, i] = 1.0 / a
    got = local_weights(mats, weight_method) if n > 1 else np.ones((len(combos), 1))
    deviation = np.max(np.abs(np.log(got) - np.log(w)[None, :]), axis=1)
    last = None
    for k in np.argsort(deviation, kind="stable"):
        report = check(mats[k])
        if report.accepted:
            return mats[k], report
        last = report
    reason = last.failure_reason() if last is not None else ""
    raise CalibrationError(f"subtree {name!r}: no {scale} matrix near the fitted weights "
                           f"{np.round(w, 4).tolist()} passes the consistency rule ({reason}); "
                           "try --scale continuous or a smaller --max-ratio")


@dataclass
class MethodFit:
    """Everything fitted for one method: local weights, snapped matrices and their consistency."""

    fit: FitResult
    matrices: dict[str, np.ndarray] = field(default_factory=dict)
    reports: dict[str, ConsistencyReport] = field(default_factory=dict)
    ranges: tuple[np.ndarray, np.ndarray] | None = None


def snap_tree(tree: WeightTree, fit: FitResult, scale: str, weight_method: str,
              check: Callable[[np.ndarray, str], ConsistencyReport]) -> MethodFit:
    out = MethodFit(fit)
    for node in tree.top_down():
        matrix, report = judgement_matrix(fit.local[node], scale, weight_method,
                                          lambda m, node=node: check(m, node), node)
        out.matrices[node] = matrix
        out.reports[node] = report
    return out


def moved_judgements(children: Mapping[str, Sequence[str]], before: Mapping[str, np.ndarray],
                     after: Mapping[str, np.ndarray], top: int = 10) -> list[tuple[str, str, str, float, float]]:
    """(subtree, child i, child j, a_ij before, after) of the judgements that moved most (in log)."""
    moved = []
    for node, kids in children.items():
        a, b = np.asarray(before[node]), np.asarray(after[node])
        for i in range(len(kids)):
            for j in range(i + 1, len(kids)):
                moved.append((abs(np.log(b[i, j] / a[i, j])), node, kids[i], kids[j], float(a[i, j]),
                              float(b[i, j])))
    moved.sort(key=lambda m: -m[0])
    return [m[1:] for m in moved[:top] if m[0] > 1e-9]
