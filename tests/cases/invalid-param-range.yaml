stages:
  demos:
    kind: load_demos
    params: { files: "a/*.csv", min_samples: 1 }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
    params:
      samples: 1
      method: warp
