# yaml-language-server: $schema=./schema.json
# The 2007 structure (one GMM per frame, product of the frames' regressions per time step) against task-parameterized
# GMM (one GMM over every frame's coordinates, product per component, then regression; Calinon 2016) on the same
# demos: 10 demo seeds x 3, 5, 10 demos, K = 8, for the mouse task's new positions and for the file or the bin moved
# during the motion (`lfd table experiments/tp-seeds.yaml`).
name: tp-seeds
description: Per-frame GMMs (2007) against task-parameterized GMM on the mouse task over 10 demo seeds and 3/5/10 demos; reach for new, moved-file and moved-bin positions
seed: 0
params:
  samples: 200
stages:
  demos:
    kind: synth_demos
    params: { task: mouse, mouse: { demos: 3 } }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: "${params.samples}", method: resample }
  constraints:
    kind: task_constraints
    inputs: { demos: aligned/demos }
    params: { objects: [file, bin] }
  gmm:
    kind: gmm
    inputs: { constraints: constraints/constraints }
    params: { components: 8, structure: per_frame }
  gmr:
    kind: gmr
    inputs: { model: gmm/model }
    params: { samples: "${params.samples}" }
  reproduction:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params:
      start: [0.15, 0.3]
      objects: { file: [0.5, 0.5], bin: [0.85, 0.8] }
  file_moved:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params:
      start: [0.15, 0.3]
      objects:
        file: [{ at_secs: 0.0, position: [0.5, 0.5] }, { at_secs: 0.5, position: [0.45, 0.25] }]
        bin: [0.85, 0.8]
  bin_moved:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params:
      start: [0.15, 0.3]
      objects:
        file: [0.5, 0.5]
        bin: [{ at_secs: 0.0, position: [0.85, 0.8] }, { at_secs: 2.2, position: [0.8, 0.45] }]
  figures:
    kind: figures
    inputs:
      constraints: constraints/constraints
      model: gmm/model
      regression: gmr/regression
      trajectory: reproduction/trajectory
matrix:
  seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  demos.mouse.demos: [3, 5, 10]
  gmm.structure: [per_frame, task_parameterized]
