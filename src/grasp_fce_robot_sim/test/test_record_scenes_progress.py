"""record_scenes progress (issue 13): k/N and an ETA per batch on stderr, nothing with --quiet."""

import re

from grasp_fce_robot_sim.record_scenes import main

LINE = re.compile(
    r"record_scenes: batch (\d+)/(\d+) \((\d+)%\) \(batch id (\d+), \d+ clusters, (\d+) frames so far\); "
    r"elapsed (\d+\.\d) s, ETA (\d+\.\d) s"
)


def test_one_progress_line_per_batch_with_k_of_n_and_eta(tmp_path, capsys):
    rc = main(["-o", str(tmp_path / "bag"), "-n", "3", "--resolution", "64x48", "--seed", "3",
               "--picks-per-batch", "1", "--first-batch-id", "5"])
    assert rc == 0
    captured = capsys.readouterr()
    lines = [m for m in map(LINE.fullmatch, captured.err.splitlines()) if m]
    assert len(lines) == 3, captured.err
    assert [(int(m[1]), int(m[2]), int(m[3]), int(m[4])) for m in lines] == [
        (1, 3, 33, 5), (2, 3, 67, 6), (3, 3, 100, 7)
    ]
    frames = [int(m[5]) for m in lines]
    assert frames == sorted(frames) and frames[-1] <= 6 and frames[0] >= 1
    elapsed = [float(m[6]) for m in lines]
    etas = [float(m[7]) for m in lines]
    assert elapsed == sorted(elapsed)
    assert etas[-1] == 0.0
    # ETA after batch 1 = the mean time per batch so far x the batches left (to the printed 0.1 s)
    assert abs(etas[0] - elapsed[0] * 2) <= 0.15
    assert "record_scenes: batch" not in captured.out  # progress goes to stderr, the report to stdout
    assert f"wrote {frames[-1] * 5} messages" in captured.out  # the count of the last line is the bag's


def test_quiet_prints_no_progress(tmp_path, capsys):
    assert main(["-o", str(tmp_path / "bag"), "-n", "2", "--resolution", "64x48", "-q"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""
