"""fce_calibrate: a planted model is recovered, the written file is a valid evaluator configuration,
and bad data (contradictory labels, too few frames, unknown clusters) is refused without writing."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grasp_fce_common.parameter_file import find_config
from grasp_fce_evaluator.calibration import (
    SAATY_VALUES,
    CalibrationError,
    CalibrationOptions,
    fit_data,
    improved_tree,
    judgement_matrix,
    loss_and_gradient,
)
from grasp_fce_evaluator.calibration_cli import main as calibrate_main
from grasp_fce_evaluator.calibration_data import (
    DatasetError,
    LabelledFrame,
    frame_record,
    parse_dataset,
    write_dataset,
)
from grasp_fce_evaluator.calibration_run import calibrate_parameters, evaluators, folds_of
from grasp_fce_evaluator.consistency import check_consistency
from grasp_fce_evaluator.model_config import load_parameter_file

#: Planted judgements (local weights per subtree), far from the shipped ones.
PLANTED = {"priority": [0.1, 0.5, 0.25, 0.15], "e11": [0.6, 0.3, 0.1], "e12": [0.7, 0.1, 0.1, 0.1],
           "e13": [0.2, 0.5, 0.3], "e14": [1.0], "e210": [0.34, 0.33, 0.33], "e211": [0.4, 0.3, 0.2, 0.1]}
CONFIG = find_config("evaluator.yaml", "grasp_fce_evaluator")
PLANTED_SCALE = 40.0    # Gumbel noise 1/40 on scores in [0, 1]: the reference is a Plackett-Luce draw


def planted_flat(flat_config: dict) -> dict:
    out = dict(flat_config)
    for name, w in PLANTED.items():
        w = np.asarray(w)
        out[f"model.{name}.matrix"] = list((w[:, None] / w[None, :]).ravel())
    return out


def planted_frames(flat_config: dict, count: int, seed: int, outcomes: bool = False) -> list[LabelledFrame]:
    """Frames whose reference orders (and outcomes) come from the planted judgements plus noise."""
    planted = evaluators(planted_flat(flat_config))["improved"]
    rng = np.random.default_rng(seed)
    frames = []
    for k in range(count):
        b = int(rng.integers(4, 9))
        x = rng.normal(size=(b, len(planted.leaves))) * 10.0
        s = planted.leaf_desirability(x) @ planted.leaf_weights
        noisy = s + rng.gumbel(size=b) / PLANTED_SCALE
        order = np.argsort(-noisy, kind="stable")
        labels = {}
        if outcomes:   # success iff the noisy planted score is in the frame's upper quarter
            labels = {int(r): ("success" if noisy[r] >= np.quantile(noisy, 0.75) else "failed") for r in range(b)}
        frames.append(LabelledFrame(f"f{k}", f"g{k % 4}", tuple(str(i) for i in range(b)), x,
                                    tuple(int(i) for i in order), labels))
    return frames


@pytest.mark.parametrize(("scale", "tolerance"), [("continuous", 0.02), ("saaty", 0.03)])
def test_planted_judgements_are_recovered(flat_config, scale, tolerance):
    """150 frames of 4-8 clusters: every global leaf weight within `tolerance` of the planted one
    (continuous ratios; Saaty's scale rounds each judgement, so a little more)."""
    frames = planted_frames(flat_config, 150, seed=5)
    truth = evaluators(planted_flat(flat_config))["improved"].leaf_weights
    shipped = evaluators(flat_config)["improved"].leaf_weights
    assert np.abs(shipped - truth).max() > 0.15          # the prior is far from the truth
    cal = calibrate_parameters(frames, flat_config, CalibrationOptions(scale=scale, regularisation=0.0))
    fitted = evaluators(cal.flat)["improved"].leaf_weights
    assert np.abs(fitted - truth).max() < tolerance
    if scale == "saaty":
        for name in PLANTED:
            m = np.asarray(cal.flat[f"model.{name}.matrix"])
            assert all(np.isclose(v, SAATY_VALUES, atol=1e-6).any() for v in m), name


def test_outcome_objective_learns_which_picks_succeed(flat_config):
    """Outcomes only (success iff the planted score is in the upper quarter): after calibration the first
    pick of fresh frames succeeds far more often than with the shipped judgements."""
    train = [LabelledFrame(f.frame_id, f.group, f.labels, f.values, None, f.outcomes)
             for f in planted_frames(flat_config, 120, seed=11, outcomes=True)]
    test = planted_frames(flat_config, 120, seed=12, outcomes=True)
    cal = calibrate_parameters(train, flat_config, CalibrationOptions(objective="auto", regularisation=0.0))
    assert cal.objective == "outcomes"

    def safety(flat):
        ev = evaluators(flat)["improved"]
        return np.mean([int(ev.evaluate(f.values).order[0]) in f.clean_rows for f in test])

    assert safety(cal.flat) > 0.9
    assert safety(cal.flat) > safety(flat_config) + 0.2


def test_fitted_score_is_the_evaluators_order(flat_config):
    """The premise of calibration: under M(., +) the evaluator's order sorts u @ leaf weights."""
    ev = evaluators(flat_config)["improved"]
    rng = np.random.default_rng(2)
    for _ in range(30):
        x = rng.normal(size=(int(rng.integers(2, 12)), 16)) * 5.0
        s = ev.leaf_desirability(x) @ ev.leaf_weights
        result = ev.evaluate(x)
        assert np.allclose(result.scores, s, atol=1e-12)
        assert list(result.order) == list(np.lexsort((np.arange(len(s)), -result.scores)))


@pytest.mark.parametrize("objective", ["reference", "outcomes", "first_pick", "both"])
def test_objective_gradient_matches_finite_differences(flat_config, objective):
    frames = planted_frames(flat_config, 12, seed=3, outcomes=True)
    ev = evaluators(flat_config)["improved"]
    tree = improved_tree(ev.model)
    f = loss_and_gradient(tree, fit_data(frames, ev.leaf_desirability), objective, ev.local_weights,
                          CalibrationOptions(regularisation=0.3))
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(0, 2, f.n_theta), [np.log(20.0), 0.4]])
    _, grad = f(x)
    h = 1e-6
    numeric = np.array([(f(x + h * e)[0] - f(x - h * e)[0]) / (2 * h) for e in np.eye(x.size)])
    assert np.allclose(grad, numeric, rtol=1e-4, atol=1e-6)


def test_judgement_matrix_is_on_the_scale_reciprocal_and_consistent():
    def check(m):
        return check_consistency(m, "t", 0.5)

    w = np.array([0.62, 0.21, 0.12, 0.05])
    m, report = judgement_matrix(w, "saaty", "geometric_mean", check, "t")
    assert report.accepted
    assert np.allclose(m * m.T, 1.0) and np.allclose(np.diag(m), 1.0)
    assert all(np.isclose(v, SAATY_VALUES).any() for v in m.ravel())
    assert m[0, 3] == 9.0 or m[0, 3] == 8.0 or m[0, 3] == 7.0    # 12.4 : 1 clipped to the scale's end region
    c, report = judgement_matrix(w, "continuous", "geometric_mean", check, "t")
    assert np.allclose(c, w[:, None] / w[None, :], rtol=1e-5) and report.mu < 1e-9

    def refuse(m):
        return check_consistency(m, "t", 0.01)   # sigma 0.01: only a perfectly consistent matrix passes

    with pytest.raises(CalibrationError, match="subtree 't': no saaty matrix"):
        judgement_matrix(np.array([0.7, 0.2, 0.1]), "saaty", "geometric_mean", refuse, "t")


def test_folds_hold_out_whole_groups(flat_config):
    frames = planted_frames(flat_config, 12, seed=1)
    plan = folds_of(frames, 5, seed=0)
    assert [name for name, _ in plan] == ["g0", "g1", "g2", "g3"]
    for name, held in plan:
        assert {frames[k].group for k in held} == {name}
    assert sorted(k for _, held in plan for k in held) == list(range(12))


def _write(tmp_path, frames, leaves, name="data.json"):
    path = tmp_path / name
    write_dataset(path, leaves, [frame_record(f.frame_id, f.group, list(f.labels), f.values, leaves,
                                              [f.labels[r] for r in f.reference] if f.reference else None,
                                              {f.labels[r]: o for r, o in f.outcomes.items()}) for f in frames])
    return path


def test_cli_writes_a_loadable_consistent_file_and_a_report(flat_config, tmp_path, capsys):
    leaves = evaluators(flat_config)["improved"].leaves
    data = _write(tmp_path, planted_frames(flat_config, 40, seed=7, outcomes=True), leaves)
    out, report = tmp_path / "cal.yaml", tmp_path / "report.json"
    code = calibrate_main([str(data), "--config", str(CONFIG), "--output", str(out), "--report", str(report),
                           "--folds", "2", "--bootstrap", "200", "--json"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    flat = load_parameter_file(out)
    ev = evaluators(flat)                                 # builds = every consistency check passes
    assert all(r.accepted for r in ev["improved"].consistency + ev["existing"].baseline_consistency)
    assert flat["model.leaves"] == flat_config["model.leaves"]          # the tree is the input's
    assert all(isinstance(v, float) for v in flat["model.e12.matrix"])  # rcl needs homogeneous doubles
    doc = json.loads(printed.strip().splitlines()[-1])
    assert doc["held_out"]["improved"]["after"]["ap"] > doc["held_out"]["improved"]["before"]["ap"]
    assert json.loads(report.read_text())["frames"] == 40
    assert "held-out" in printed and "judgements that moved most" in printed


def _refused(argv, capsys, out):
    code = calibrate_main(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("fce_calibrate: error: ") and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
    return err


def test_cli_refuses_bad_data_and_writes_nothing(flat_config, tmp_path, capsys):
    leaves = evaluators(flat_config)["improved"].leaves
    out = tmp_path / "cal.yaml"
    frames = planted_frames(flat_config, 12, seed=8)
    # too few frames
    small = _write(tmp_path, frames[:3], leaves, "small.json")
    assert "too few frames: 3" in _refused([str(small), "--output", str(out)], capsys, out)
    # contradictory: the same factor table with two different reference orders
    twin = LabelledFrame("twin", "g9", frames[0].labels, frames[0].values, tuple(reversed(frames[0].reference)))
    contra = _write(tmp_path, [*frames, twin], leaves, "contra.json")
    assert "contradictory labels" in _refused([str(contra), "--output", str(out)], capsys, out)
    # outcomes for a cluster the frame does not have
    doc = json.loads(_write(tmp_path, frames, leaves, "unknown.json").read_text())
    doc["frames"][2]["outcomes"] = {"99": "success"}
    (tmp_path / "unknown.json").write_text(json.dumps(doc))
    err = _refused([str(tmp_path / "unknown.json"), "--output", str(out)], capsys, out)
    assert "cluster '99' is not in the frame" in err
    # a reference order that repeats a cluster
    doc["frames"][2].pop("outcomes")
    doc["frames"][2]["reference_order"] = [0, 0, 1, 2]
    (tmp_path / "repeat.json").write_text(json.dumps(doc))
    assert "reference_order" in _refused([str(tmp_path / "repeat.json"), "--output", str(out)], capsys, out)
    # outcomes of one class only: nothing to learn
    doc = json.loads(_write(tmp_path, frames, leaves, "one_class.json").read_text())
    for entry in doc["frames"]:
        entry.pop("reference_order")
        entry["outcomes"] = {c["id"]: "success" for c in entry["clusters"]}
    (tmp_path / "one_class.json").write_text(json.dumps(doc))
    assert "both successful and unsuccessful" in _refused([str(tmp_path / "one_class.json"), "--output",
                                                           str(out)], capsys, out)


def test_dataset_errors_name_the_frame_and_field(flat_config):
    leaves = evaluators(flat_config)["improved"].leaves
    values = {leaf: 1.0 for leaf in leaves}
    base = {"id": "a", "clusters": [{"id": 1, "absolute": values}, {"id": 2, "absolute": values}]}
    with pytest.raises(DatasetError, match=r"frame 'a'.*neither 'reference_order' nor 'outcomes'"):
        parse_dataset({"frames": [base]}, leaves)
    with pytest.raises(DatasetError, match=r"outcomes\['1'\] = 'ok'"):
        parse_dataset({"frames": [{**base, "outcomes": {"1": "ok"}}]}, leaves)
    with pytest.raises(DatasetError, match="contradictory labels: the reference order's first pick '1'"):
        parse_dataset({"frames": [{**base, "reference_order": [1, 2],
                                   "outcomes": {"1": "failed", "2": "success"}}]}, leaves)
    bad = {**base, "clusters": [{"id": 1, "absolute": {**values, "e24": "x"}}], "reference_order": [1]}
    with pytest.raises(DatasetError, match="e24"):
        parse_dataset({"frames": [bad]}, leaves)
