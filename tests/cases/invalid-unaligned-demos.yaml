# Task-space constraints need demos on a common time base: wiring them straight from the loader is an error
# before anything runs, naming both ends.
stages:
  demos:
    kind: synth_demos
    params: { task: mouse }
  constraints:
    kind: task_constraints
    inputs: { demos: demos/demos }
    params: { objects: [file, bin] }
