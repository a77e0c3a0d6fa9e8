# yaml-language-server: $schema=./schema.json
# Mouse task: how the number of GMM components changes the reproduction (K = 2 vs K = 3, and K = 8).
name: mouse-k-sweep
description: A sweep over gmm.components; upstream stages are shared
seed: 3
params:
  samples: 200
matrix:
  gmm.components: [2, 3, 8]
stages:
  demos:
    kind: load_demos
    params: { files: data/mouse-3/*.csv }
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
    params: { components: 8 }
  gmr:
    kind: gmr
    inputs: { model: gmm/model }
    params: { samples: "${params.samples}" }
  reproduction:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params:
      start: [0.15, 0.3]
      objects:
        file: [0.5, 0.5]
        bin: [0.85, 0.8]
  figures:
    kind: figures
    inputs:
      constraints: constraints/constraints
      model: gmm/model
      regression: gmr/regression
      trajectory: reproduction/trajectory
