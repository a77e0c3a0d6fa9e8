name: sweep
seed: 1
params:
  n: 50
matrix:
  aligned.samples: [20, 40]
  aligned.method: [dtw, resample]
stages:
  demos:
    kind: load_demos
    params: { files: "../../experiments/data/mouse-3/*.csv" }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params: { samples: "${params.n}" }
