# Evaluator parameters with CALIBRATED judgements (fce_calibrate; docs/fce.md 'Calibration').
# Input (options, tree, prior judgements): config/evaluator.yaml
# Data: /tmp/calibdata/calib_101-104.json (320 frames; groups seed101, seed102, seed103, seed104)
# Objective both, scale saaty, max ratio 9, regularisation 0.002, range quantile 0.
# Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out figures on seeds 1, 2: docs/accuracy.md
# Held-out (4 folds over groups): improved AP 17.76 % -> 22.32 %, first-pick safety 83.33 % -> 83.96 %.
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
        matrix: [1.0, 1.0, 1.0, 3.0, 1.0, 1.0, 2.0, 3.0, 1.0, 0.5, 1.0, 1.0, 0.333333, 0.333333, 1.0, 1.0]
        rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101, seed102,
          seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade
          --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out
          figures on seeds 1, 2: docs/accuracy.md)'
      e11:
        children: [e21, e22, e23]
        matrix: [1.0, 0.5, 0.333333, 2.0, 1.0, 0.5, 3.0, 2.0, 1.0]
        rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101, seed102,
          seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade
          --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out
          figures on seeds 1, 2: docs/accuracy.md)'
      e12:
        children: [e24, e25, e26, e27]
        matrix: [1.0, 9.0, 6.0, 9.0, 0.111111, 1.0, 1.0, 1.0, 0.166667, 1.0, 1.0, 2.0, 0.111111, 1.0, 0.5, 1.0]
        rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101, seed102,
          seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade
          --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out
          figures on seeds 1, 2: docs/accuracy.md)'
      e13:
        children: [e28, e29, e210]
        matrix: [1.0, 0.111111, 0.5, 9.0, 1.0, 4.0, 2.0, 0.25, 1.0]
        rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101, seed102,
          seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade
          --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out
          figures on seeds 1, 2: docs/accuracy.md)'
      e14:
        children: [e211]
        matrix: [1.0]
        rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101, seed102,
          seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade
          --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out
          figures on seeds 1, 2: docs/accuracy.md)'
      e210:
        children: [x210, y210, z210]
        matrix: [1.0, 1.0, 0.2, 1.0, 1.0, 0.333333, 5.0, 3.0, 1.0]
        rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101, seed102,
          seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade
          --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out
          figures on seeds 1, 2: docs/accuracy.md)'
      e211:
        children: [x211, y211, z211, theta211]
        matrix: [1.0, 9.0, 2.0, 3.0, 0.111111, 1.0, 0.25, 0.333333, 0.5, 4.0, 1.0, 3.0, 0.333333, 3.0, 0.333333,
          1.0]
        rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101, seed102,
          seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade
          --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out
          figures on seeds 1, 2: docs/accuracy.md)'
      resolution: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.5, 0.01, 0.0001, 0.0001, 0.0001, 0.01, 0.01, 0.01,
        0.01]
    baseline:
      criteria: [e11, e12, e13, e14]
      criteria_matrix: [1.0, 2.0, 1.0, 5.0, 0.5, 1.0, 1.0, 3.0, 1.0, 1.0, 1.0, 3.0, 0.2, 0.333333, 0.333333, 1.0]
      criteria_rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101,
        seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
        expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
        seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      e11:
        leaves: [e21, e22, e23]
        matrix: [1.0, 0.5, 0.333333, 2.0, 1.0, 0.333333, 3.0, 3.0, 1.0]
        rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101, seed102,
          seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade
          --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out
          figures on seeds 1, 2: docs/accuracy.md)'
      e12:
        leaves: [e24, e25, e26, e27]
        matrix: [1.0, 9.0, 7.0, 9.0, 0.111111, 1.0, 1.0, 1.0, 0.142857, 1.0, 1.0, 1.0, 0.111111, 1.0, 1.0, 1.0]
        rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101, seed102,
          seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade
          --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out
          figures on seeds 1, 2: docs/accuracy.md)'
      e13:
        leaves: [e28, e29, x210, y210, z210]
        matrix: [1.0, 0.111111, 1.0, 1.0, 1.0, 9.0, 1.0, 9.0, 9.0, 9.0, 1.0, 0.111111, 1.0, 1.0, 1.0, 1.0, 0.111111,
          1.0, 1.0, 1.0, 1.0, 0.111111, 1.0, 1.0, 1.0]
        rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101, seed102,
          seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade
          --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out
          figures on seeds 1, 2: docs/accuracy.md)'
      e14:
        leaves: [x211, y211, z211, theta211]
        matrix: [1.0, 9.0, 2.0, 6.0, 0.111111, 1.0, 0.333333, 0.5, 0.5, 3.0, 1.0, 2.0, 0.166667, 2.0, 0.5, 1.0]
        rationale: 'calibrated by fce_calibrate (both objective, saaty scale, 320 frames of groups seed101, seed102,
          seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade
          --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out
          figures on seeds 1, 2: docs/accuracy.md)'
      range_low: [-39.9997, -39.9999, 4.08098, 0.0, 0.11855358883914244, 55.6492, 93.4916, 1.0, 8.170559837174988,
        -0.999992, -0.9998754995494691, -0.48489325580388287, -348.639, -227.833, 113.634, -89.7746196819683]
      range_high: [818.157, 421.0092576627601, 321.366, 100.0, 0.473644, 529.335, 123.9944986769209, 6.0, 150.39532206291366,
        0.9992524648067601, 0.999933, 0.8765610812231455, 339.537, 226.025, 430.91901844252146, 89.81313967382795]
