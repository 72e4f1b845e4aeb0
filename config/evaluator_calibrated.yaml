# Evaluator parameters with CALIBRATED judgements (fce_calibrate; docs/fce.md 'Calibration').
# Input (options, tree, prior judgements): config/evaluator.yaml
# Data: /tmp/calibdata/calib_101-104.json (320 frames; groups seed101, seed102, seed103, seed104)
# Objective first_pick, scale continuous, max ratio 1000, regularisation 0, range quantile 0.
# Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md
# Held-out (4 folds over groups): improved AP 17.71 % -> 19.48 %, first-pick safety 89.97 % -> 97.81 %.
/evaluator_node:
  ros__parameters:
    method: improved_fce
    sigma: 0.5
    operator: weighted_average
    membership: triangular
    gaussian_spread: 0.5
    grades: 0
    ordering: expected_grade
    weight_method: geometric_mean
    consistency_rule: all
    ri_table: saaty1980
    calibration_quantile: 0.9
    calibration_samples: 20000
    calibration_seed: 20220311
    reciprocal_tolerance: 0.001
    degenerate_value: 0.5
    pose_difference: signed
    pose_leaves: [x211, y211, z211, theta211]
    explanation_leaves: 3
    model_file: ''
    model:
      root: priority
      leaves: [e21, e22, e23, e24, e25, e26, e27, e28, e29, x210, y210, z210, x211, y211, z211, theta211]
      effects: [1, 1, 1, 1, -1, -1, -1, -1, 1, -1, -1, -1, -1, -1, -1, -1]
      subtrees: [priority, e11, e12, e13, e14, e210, e211]
      priority:
        children: [e11, e12, e13, e14]
        matrix: [1.0, 0.0285566, 1.4855, 0.822624, 35.0182, 1.0, 52.0196, 28.8068, 0.673174, 0.0192235, 1.0, 0.553768,
          1.21562, 0.034714, 1.80581, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      e11:
        children: [e21, e22, e23]
        matrix: [1.0, 0.00171267, 0.00562772, 583.884, 1.0, 3.28593, 177.692, 0.304328, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      e12:
        children: [e24, e25, e26, e27]
        matrix: [1.0, 488.674, 107.665, 363.465, 0.00204635, 1.0, 0.22032, 0.743779, 0.00928807, 4.53885, 1.0, 3.3759,
          0.0027513, 1.34449, 0.296217, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      e13:
        children: [e28, e29, e210]
        matrix: [1.0, 0.00145848, 0.00541974, 685.645, 1.0, 3.71602, 184.511, 0.269105, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      e14:
        children: [e211]
        matrix: [1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      e210:
        children: [x210, y210, z210]
        matrix: [1.0, 0.205395, 0.207404, 4.86867, 1.0, 1.00978, 4.82151, 0.990315, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      e211:
        children: [x211, y211, z211, theta211]
        matrix: [1.0, 11.1199, 1.26836, 1.24812, 0.0899289, 1.0, 0.114063, 0.112242, 0.78842, 8.76708, 1.0, 0.98404,
          0.801205, 8.90932, 1.01622, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      resolution: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.5, 0.01, 0.0001, 0.0001, 0.0001, 0.01, 0.01, 0.01,
        0.01]
    baseline:
      criteria: [e11, e12, e13, e14]
      criteria_matrix: [1.0, 0.0166084, 0.785164, 3.17385, 60.2105, 1.0, 47.2752, 191.1, 1.27362, 0.0211527, 1.0,
        4.04228, 0.315075, 0.00523286, 0.247385, 1.0]
      criteria_rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups
        seed101, seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104
        --orderings expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families
        per seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      e11:
        leaves: [e21, e22, e23]
        matrix: [1.0, 0.0162504, 0.0258863, 61.5369, 1.0, 1.59297, 38.6305, 0.627758, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      e12:
        leaves: [e24, e25, e26, e27]
        matrix: [1.0, 78.0018, 95.814, 164.375, 0.0128202, 1.0, 1.22836, 2.10732, 0.0104369, 0.814094, 1.0, 1.71556,
          0.00608365, 0.474536, 0.5829, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      e13:
        leaves: [e28, e29, x210, y210, z210]
        matrix: [1.0, 0.00778597, 0.300032, 0.212539, 1.29663, 128.436, 1.0, 38.535, 27.2977, 166.534, 3.33298,
          0.0259504, 1.0, 0.708386, 4.32164, 4.70502, 0.0366331, 1.41166, 1.0, 6.10069, 0.77123, 0.00600478, 0.231394,
          0.163916, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      e14:
        leaves: [x211, y211, z211, theta211]
        matrix: [1.0, 17.5851, 1.11048, 6.08322, 0.0568663, 1.0, 0.0631488, 0.345931, 0.900511, 15.8356, 1.0, 5.47802,
          0.164387, 2.89075, 0.182548, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed, commit b9a4faf). Held-out figures on seeds 1, 2 and 5, 6: docs/accuracy.md)'
      range_low: [-39.9997, -39.9999, 4.08098, 0.0, 0.11855358883914244, 55.6492, 93.4916, 1.0, 8.170559837174988,
        -0.999992, -0.9998754995494691, -0.48489325580388287, -348.639, -227.833, 113.634, -89.7746196819683]
      range_high: [818.157, 421.0092576627601, 321.366, 100.0, 0.473644, 529.335, 123.9944986769209, 6.0, 150.39532206291366,
        0.9992524648067601, 0.999933, 0.8765610812231455, 339.537, 226.025, 430.91901844252146, 89.81313967382795]
