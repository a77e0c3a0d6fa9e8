# yaml-language-server: $schema=../schema.json
# The experiment `lfd record mouse` runs when you press "learn": the demos you drew in this folder, time-aligned,
# turned into constraints relative to the file and the bin, a GMM whose number of components is chosen by
# leaving one demo out, GMR over time, and the reproduction for the start, file and bin now on screen (the
# recorder sets `reproduction.start` and `reproduction.objects` with `--set`). Edit it here to change the
# learning; `lfd run learn.yaml --set ...` with the same values gives what the page shows.
name: recorded
description: Mouse-task demos drawn with the recorder; reproduction for the objects on screen
seed: 1
params:
  samples: 200
stages:
  demos:
    kind: load_demos
    params: { files: "*.csv" }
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
    params: { components: { min: 2, max: 6 } }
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
