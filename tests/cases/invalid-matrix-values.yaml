matrix:
  aligned.samples: [20, 1, many]
stages:
  demos:
    kind: load_demos
    params: { files: "a/*.csv" }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
