# Synthetic demos are 2-D, so a 3-number start is wrong before anything runs.
stages:
  demos:
    kind: synth_demos
    params: { task: mouse }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: 50 }
  constraints:
    kind: task_constraints
    inputs: { demos: aligned/demos }
    params: { objects: [file, bin] }
  gmm:
    kind: gmm
    inputs: { constraints: constraints/constraints }
  gmr:
    kind: gmr
    inputs: { model: gmm/model }
  reproduction:
    kind: reproduce
    inputs: { regression: gmr/regression }
    params:
      start: [0.1, 0.2, 0.0]
      objects: { file: [0.5, 0.5, 0.0], bin: [0.8, 0.8, 0.0] }
