stages:
  demos:
    kind: load_demo
    params: { files: "a/*.csv" }
  aligned:
    kind: allign
    inputs: { demos: demos/demos }
