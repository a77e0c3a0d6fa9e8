# The frames are known at load time from `task_constraints`: an object that is not one, and a frame without a
# position, are errors at their YAML lines.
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
      start: [0.1, 0.2]
      objects: { file: [0.5, 0.5], bni: [0.8, 0.8] }
