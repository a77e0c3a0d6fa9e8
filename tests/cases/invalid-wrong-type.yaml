stages:
  demos:
    kind: load_demos
    params: { files: "a/*.csv" }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
  again:
    kind: align
    inputs: { demos: aligned/report }
