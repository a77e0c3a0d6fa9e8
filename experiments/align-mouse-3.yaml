# yaml-language-server: $schema=./schema.json
# Load three demonstrations of the mouse task and put them on a common time base.
name: align-mouse-3
description: Mouse task (start → file → bin), three demos, time-aligned by DTW
seed: 3
params:
  samples: 200          # samples per aligned demo, shared by the stages below
stages:
  demos:
    kind: load_demos
    params:
      files: data/mouse-3/*.csv
  aligned:
    kind: align
    inputs:
      demos: demos/demos
    params:
      samples: ${params.samples}
      method: dtw
      band: 40
  resampled:
    kind: align
    description: plain normalized-time resampling, for comparison
    inputs:
      demos: demos/demos
    params:
      samples: ${params.samples}
      method: resample
