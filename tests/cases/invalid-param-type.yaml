stages:
  demos:
    kind: load_demos
    params: { files: "a/*.csv" }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params:
      samples: many
