# Evaluator node (grasp_fce_evaluator): options AND the evaluation model.
# The CLI fce_evaluate reads this same file; its keys are the node's parameter
# names (nested keys become dotted names: model.e11.matrix). See docs/fce.md.
/**/evaluator_node:
  ros__parameters:
    method: improved_fce            # improved_fce | existing_fce
    sigma: 0.5                      # 0.01..2: Eq 7 perturbation spread for the consistency thresholds
    operator: weighted_average      # weighted_average | min_max | product_max | min_bounded_sum
    membership: triangular          # triangular | gaussian
    gaussian_spread: 0.5            # 0.1..2: gaussian membership width in grade steps
    grades: 0                       # 0..100; 0 = one grade per cluster of the frame
    ordering: expected_grade        # expected_grade | max_membership | assignment
    weight_method: geometric_mean   # geometric_mean (Eq 9-10) | eigenvector
    consistency_rule: all           # all | saaty | article | calibrated
    ri_table: saaty1980             # saaty1980 | saaty2005 | donegan_dodd
    calibration_quantile: 0.9       # 0.5..0.999: quantile of the real CI distribution (calibrated check)
    calibration_samples: 20000      # 1000..50000 Monte-Carlo matrices per order
    calibration_seed: 20220311      # 0..2^31-1
    reciprocal_tolerance: 0.001     # 1e-9..0.1: allowed |a_ij a_ji - 1| of the matrices below
    degenerate_value: 0.5           # 0..1: e' of a factor equal in every cluster of a frame
    pose_difference: signed         # signed (article) | magnitude
    pose_leaves: [x211, y211, z211, theta211]   # leaves that are pose differences
    explanation_leaves: 3           # 1..16 leaves named in each explanation
    model_file: ""                  # a YAML with model.* / baseline.* keys overrides those below

    # Hierarchical tree model without a cross (article Figure 7, METHOD.md 2.1).
    model:
      root: priority
      leaves: [e21, e22, e23, e24, e25, e26, e27, e28, e29, x210, y210, z210, x211, y211, z211, theta211]
      effects: [1, 1, 1, 1, -1, -1, -1, -1, 1, -1, -1, -1, -1, -1, -1, -1]
      subtrees: [priority, e11, e12, e13, e14, e210, e211]
      priority:
        children: [e11, e12, e13, e14]
        matrix: [1.0, 2.0, 2.0, 5.0,
                 0.5, 1.0, 1.0, 3.0,
                 0.5, 1.0, 1.0, 3.0,
                 0.2, 0.333333, 0.333333, 1.0]
        rationale: "finger clearance decides most failed picks; cluster (pinning) and stalk features matter alike; the robot's pose change only costs time"
      e11:
        children: [e21, e22, e23]
        matrix: [1.0, 1.0, 2.0,
                 1.0, 1.0, 2.0,
                 0.5, 0.5, 1.0]
        rationale: "the two horizontal clearances both decide finger collisions; stalk height above the belt matters half as much"
      e12:
        children: [e24, e25, e26, e27]
        matrix: [1.0, 4.0, 3.0, 5.0,
                 0.25, 1.0, 1.0, 1.0,
                 0.333333, 1.0, 1.0, 2.0,
                 0.2, 1.0, 0.5, 1.0]
        rationale: "occlusion (being pinned by other clusters) dominates; weight a little above compactness and freshness"
      e13:
        children: [e28, e29, e210]
        matrix: [1.0, 1.0, 3.0,
                 1.0, 1.0, 3.0,
                 0.333333, 0.333333, 1.0]
        rationale: "category and length decide whether the fingers can hold the stalk; its direction is secondary"
      e14:
        children: [e211]
        matrix: [1.0]
        rationale: "a single sub-factor (the pose change vector)"
      e210:
        children: [x210, y210, z210]
        matrix: [1.0, 1.0, 1.0,
                 1.0, 1.0, 1.0,
                 1.0, 1.0, 1.0]
        rationale: "no direction component is privileged a priori"
      e211:
        children: [x211, y211, z211, theta211]
        matrix: [1.0, 1.0, 1.0, 2.0,
                 1.0, 1.0, 1.0, 2.0,
                 1.0, 1.0, 1.0, 2.0,
                 0.5, 0.5, 0.5, 1.0]
        rationale: "the three translations cost alike; the rotation about Z is quick on the 4-R(2-SS) plate"

    # Existing FCE (article 2.1): flat target-criteria-scheme AHP on absolute values.
    baseline:
      criteria: [e11, e12, e13, e14]
      criteria_matrix: [1.0, 2.0, 2.0, 5.0,
                        0.5, 1.0, 1.0, 3.0,
                        0.5, 1.0, 1.0, 3.0,
                        0.2, 0.333333, 0.333333, 1.0]
      criteria_rationale: "same judgements as the improved model's root, so the comparison isolates the method"
      e11:
        leaves: [e21, e22, e23]
        matrix: [1.0, 1.0, 2.0, 1.0, 1.0, 2.0, 0.5, 0.5, 1.0]
        rationale: "as model.e11"
      e12:
        leaves: [e24, e25, e26, e27]
        matrix: [1.0, 4.0, 3.0, 5.0, 0.25, 1.0, 1.0, 1.0, 0.333333, 1.0, 1.0, 2.0, 0.2, 1.0, 0.5, 1.0]
        rationale: "as model.e12"
      e13:
        leaves: [e28, e29, x210, y210, z210]
        matrix: [1.0, 1.0, 9.0, 9.0, 9.0,
                 1.0, 1.0, 9.0, 9.0, 9.0,
                 0.111111, 0.111111, 1.0, 1.0, 1.0,
                 0.111111, 0.111111, 1.0, 1.0, 1.0,
                 0.111111, 0.111111, 1.0, 1.0, 1.0]
        rationale: "flattened model.e13 x model.e210: each direction component gets a third of the direction's share"
      e14:
        leaves: [x211, y211, z211, theta211]
        matrix: [1.0, 1.0, 1.0, 2.0, 1.0, 1.0, 1.0, 2.0, 1.0, 1.0, 1.0, 2.0, 0.5, 0.5, 0.5, 1.0]
        rationale: "as model.e211"
      # fixed "experience" ranges of the absolute values (article units), leaf order
      range_low: [-60.0, -20.0, -20.0, 40.0, 1.5, 300.0, 80.0, 1.0, 20.0, -1.0, -1.0, -1.0, -400.0, -400.0, -200.0, -180.0]
      range_high: [140.0, 120.0, 90.0, 100.0, 4.0, 1000.0, 110.0, 6.0, 120.0, 1.0, 1.0, 1.0, 400.0, 400.0, 600.0, 180.0]
