matrix:
  aligned.samples: []
  nothing.here: [1]
stages:
  demos:
    kind: load_demos
    params: { files: "a/*.csv" }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
