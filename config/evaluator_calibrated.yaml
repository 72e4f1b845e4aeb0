# Evaluator parameters with CALIBRATED judgements (fce_calibrate; docs/fce.md 'Calibration').
# Input (options, tree, prior judgements): config/evaluator.yaml
# Data: /tmp/calibdata/calib_101-104.json (320 frames; groups seed101, seed102, seed103, seed104)
# Objective first_pick, scale continuous, max ratio 1000, regularisation 0, range quantile 0.
# Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per seed). Held-out figures on seeds 1, 2: docs/accuracy.md
# Held-out (4 folds over groups): improved AP 17.76 % -> 20.83 %, first-pick safety 83.33 % -> 94.34 %.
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
        matrix: [1.0, 0.007596, 0.747504, 7.42464, 131.654649, 1.0, 98.4124, 977.489, 1.337785, 0.010161, 1.0, 9.93257,
          0.134687, 0.001023, 0.100679, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      e11:
        children: [e21, e22, e23]
        matrix: [1.0, 0.005262, 0.014027, 190.034586, 1.0, 2.66558, 71.292098, 0.375153, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      e12:
        children: [e24, e25, e26, e27]
        matrix: [1.0, 1000.0, 1000.0, 1000.0, 0.001, 1.0, 1.0, 1.0, 0.001, 1.0, 1.0, 1.0, 0.001, 1.0, 1.0, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      e13:
        children: [e28, e29, e210]
        matrix: [1.0, 0.001264, 0.006857, 790.876449, 1.0, 5.42307, 145.835734, 0.184397, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      e14:
        children: [e211]
        matrix: [1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      e210:
        children: [x210, y210, z210]
        matrix: [1.0, 0.860262, 0.005854, 1.162437, 1.0, 0.006805, 170.824536, 146.953795, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      e211:
        children: [x211, y211, z211, theta211]
        matrix: [1.0, 409.809, 1.42326, 2.10161, 0.00244, 1.0, 0.003473, 0.005128, 0.702612, 287.93799, 1.0, 1.47662,
          0.475826, 194.998294, 0.677222, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      resolution: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.5, 0.01, 0.0001, 0.0001, 0.0001, 0.01, 0.01, 0.01,
        0.01]
    baseline:
      criteria: [e11, e12, e13, e14]
      criteria_matrix: [1.0, 0.002571, 0.330454, 2.55166, 388.974896, 1.0, 128.539, 992.532, 3.02614, 0.00778, 1.0,
        7.72167, 0.391902, 0.001008, 0.129506, 1.0]
      criteria_rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups
        seed101, seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104
        --orderings expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families
        per seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      e11:
        leaves: [e21, e22, e23]
        matrix: [1.0, 0.58395, 1.64684, 1.712475, 1.0, 2.82018, 0.607224, 0.354587, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      e12:
        leaves: [e24, e25, e26, e27]
        matrix: [1.0, 745.204, 1000.0, 1000.0, 0.001342, 1.0, 1.34191, 1.34191, 0.001, 0.745206, 1.0, 1.0, 0.001,
          0.745206, 1.0, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      e13:
        leaves: [e28, e29, x210, y210, z210]
        matrix: [1.0, 0.001, 1.0, 1.0, 1.0, 1000.0, 1.0, 1000.0, 1000.0, 1000.0, 1.0, 0.001, 1.0, 1.0, 1.0, 1.0,
          0.001, 1.0, 1.0, 1.0, 1.0, 0.001, 1.0, 1.0, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      e14:
        leaves: [x211, y211, z211, theta211]
        matrix: [1.0, 2.03943, 0.002039, 2.03943, 0.490333, 1.0, 0.001, 1.0, 490.333083, 1000.0, 1.0, 1000.0, 0.490333,
          1.0, 0.001, 1.0]
        rationale: 'calibrated by fce_calibrate (first_pick objective, continuous scale, 320 frames of groups seed101,
          seed102, seed103, seed104; Data: python benchmarks/bench_prioritization.py --seed 101,102,103,104 --orderings
          expected_grade --calibrated-config none --write-dataset calib_101-104.json (20 batches x 4 families per
          seed). Held-out figures on seeds 1, 2: docs/accuracy.md)'
      range_low: [-39.9997, -39.9999, 4.08098, 0.0, 0.11855358883914244, 55.6492, 93.4916, 1.0, 8.170559837174988,
        -0.999992, -0.9998754995494691, -0.48489325580388287, -348.639, -227.833, 113.634, -89.7746196819683]
      range_high: [818.157, 421.0092576627601, 321.366, 100.0, 0.473644, 529.335, 123.9944986769209, 6.0, 150.39532206291366,
        0.9992524648067601, 0.999933, 0.8765610812231455, 339.537, 226.025, 430.91901844252146, 89.81313967382795]
