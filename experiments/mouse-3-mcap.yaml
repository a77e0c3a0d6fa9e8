# yaml-language-server: $schema=./schema.json
# The mouse task of `mouse-3`, its demonstrations read from MCAP robot logs instead of CSV (written from the same
# CSVs by `lfd convert experiments/data/mouse-3/*.csv --out experiments/data/mouse-3-mcap`): the end effector and
# the two objects as ROS 2 PoseStamped messages. The format must not change the learning: every metric of this
# lock equals `mouse-3`'s (a test compares them).
name: mouse-3-mcap
description: Mouse task with 3 demos read from MCAP logs; must learn exactly what mouse-3 learns from CSV
seed: 3
params:
  samples: 200
stages:
  demos:
    kind: load_mcap
    params:
      files: data/mouse-3-mcap/*.mcap
      dims: 2
      end_effector: { topic: /ee_pose }
      objects: { file: { topic: /objects/file }, bin: { topic: /objects/bin } }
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
      reach_tolerance: 0.02
  figures:
    kind: figures
    inputs:
      constraints: constraints/constraints
      model: gmm/model
      regression: gmr/regression
      trajectory: reproduction/trajectory
