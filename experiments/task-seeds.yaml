# yaml-language-server: $schema=./schema.json
# The shipped 2-D results over ten draws of their demonstrations (`lfd table experiments/task-seeds.yaml`):
# mouse-4 (four demos), the moved-object variants (three demos, the file moved at 0.5 s, the bin at 2.2 s) and the
# obstacle (two demos over each of three bar heights), each exactly as shipped but with generated demos; then the
# remedy measured in `mouse-seeds` applied to them: the moved-object variants from ten demos and the obstacle, each
# with K chosen by leave-one-demo-out reproduction; last, that obstacle reproduction smoothed with the bar as an
# obstacle to keep out of (`obstacle_smoothed`).
name: task-seeds
description: mouse-4, mouse-file-moved, mouse-bin-moved and obstacle over 10 demo seeds, the moved-object and obstacle variants with K chosen by held-out reproduction, and that obstacle smoothed with the bar kept out
seed: 0
params:
  samples: 200
matrix:
  seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
stages:
  four_demos:
    kind: synth_demos
    params: { task: mouse, mouse: { demos: 4 } }
  four_aligned:
    kind: align
    inputs: { demos: four_demos/demos }
    params: { samples: "${params.samples}", method: resample }
  four_constraints:
    kind: task_constraints
    inputs: { demos: four_aligned/demos }
    params: { objects: [file, bin] }
  four_gmm:
    kind: gmm
    inputs: { constraints: four_constraints/constraints }
    params: { components: 8 }
  four_gmr:
    kind: gmr
    inputs: { model: four_gmm/model }
    params: { samples: "${params.samples}" }
  mouse_4:
    kind: reproduce
    inputs: { regression: four_gmr/regression }
    params:
      start: [0.15, 0.3]
      objects: { file: [0.5, 0.5], bin: [0.85, 0.8] }
  three_demos:
    kind: synth_demos
    params: { task: mouse, mouse: { demos: 3 } }
  three_aligned:
    kind: align
    inputs: { demos: three_demos/demos }
    params: { samples: "${params.samples}", method: resample }
  three_constraints:
    kind: task_constraints
    inputs: { demos: three_aligned/demos }
    params: { objects: [file, bin] }
  three_gmm:
    kind: gmm
    inputs: { constraints: three_constraints/constraints }
    params: { components: 8 }
  three_gmr:
    kind: gmr
    inputs: { model: three_gmm/model }
    params: { samples: "${params.samples}" }
  file_moved:
    kind: reproduce
    inputs: { regression: three_gmr/regression }
    params:
      start: [0.15, 0.3]
      objects:
        file: [{ at_secs: 0.0, position: [0.5, 0.5] }, { at_secs: 0.5, position: [0.45, 0.25] }]
        bin: [0.85, 0.8]
  bin_moved:
    kind: reproduce
    inputs: { regression: three_gmr/regression }
    params:
      start: [0.15, 0.3]
      objects:
        file: [0.5, 0.5]
        bin: [{ at_secs: 0.0, position: [0.85, 0.8] }, { at_secs: 2.2, position: [0.8, 0.45] }]
  bar_demos:
    kind: synth_demos
    params: { task: obstacle, obstacle: { demos: 2, heights: [0.2, 0.3, 0.4] } }
  bar_aligned:
    kind: align
    inputs: { demos: bar_demos/demos }
    params: { samples: "${params.samples}", method: resample }
  bar_constraints:
    kind: task_constraints
    inputs: { demos: bar_aligned/demos }
    params: { objects: [obstacle, goal] }
  bar_gmm:
    kind: gmm
    inputs: { constraints: bar_constraints/constraints }
    params: { components: [4, 6, 8], select: held_out }
  bar_gmr:
    kind: gmr
    inputs: { model: bar_gmm/model }
    params: { samples: "${params.samples}" }
  obstacle:
    kind: reproduce
    inputs: { regression: bar_gmr/regression }
    params:
      start: [0.0, 0.0]
      objects: { obstacle: [0.4305, 0.3430], goal: [1.0, 0.0] }
      obstacles: { obstacle: { bar_to: [0.5, 0.0], width: 0.03 } }
  ten_demos:
    kind: synth_demos
    params: { task: mouse, mouse: { demos: 10 } }
  ten_aligned:
    kind: align
    inputs: { demos: ten_demos/demos }
    params: { samples: "${params.samples}", method: resample }
  ten_constraints:
    kind: task_constraints
    inputs: { demos: ten_aligned/demos }
    params: { objects: [file, bin] }
  ten_gmm:
    kind: gmm
    inputs: { constraints: ten_constraints/constraints }
    params: { components: [4, 8, 12, 16], select: reproduction }
  ten_gmr:
    kind: gmr
    inputs: { model: ten_gmm/model }
    params: { samples: "${params.samples}" }
  file_moved_ten:
    kind: reproduce
    inputs: { regression: ten_gmr/regression }
    params:
      start: [0.15, 0.3]
      objects:
        file: [{ at_secs: 0.0, position: [0.5, 0.5] }, { at_secs: 0.5, position: [0.45, 0.25] }]
        bin: [0.85, 0.8]
  bin_moved_ten:
    kind: reproduce
    inputs: { regression: ten_gmr/regression }
    params:
      start: [0.15, 0.3]
      objects:
        file: [0.5, 0.5]
        bin: [{ at_secs: 0.0, position: [0.85, 0.8] }, { at_secs: 2.2, position: [0.8, 0.45] }]
  bar_chosen_gmm:
    kind: gmm
    inputs: { constraints: bar_constraints/constraints }
    params: { components: [4, 6, 8], select: reproduction }
  bar_chosen_gmr:
    kind: gmr
    inputs: { model: bar_chosen_gmm/model }
    params: { samples: "${params.samples}" }
  obstacle_chosen:
    kind: reproduce
    inputs: { regression: bar_chosen_gmr/regression }
    params:
      start: [0.0, 0.0]
      objects: { obstacle: [0.4305, 0.3430], goal: [1.0, 0.0] }
      obstacles: { obstacle: { bar_to: [0.5, 0.0], width: 0.03 } }
  obstacle_smoothed:
    kind: smooth
    inputs: { trajectory: obstacle_chosen/trajectory }
    params:
      obstacles: { obstacle: { bar_to: [0.5, 0.0], width: 0.03 } }
