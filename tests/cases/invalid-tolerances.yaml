tolerances:
  "*": { abs: 1e-9 }
  aligned/demoss: { abs: 1e-9 }
  algned: { rel: 1e-6 }
  demos: { abs: -1 }
stages:
  demos:
    kind: load_demos
    params: { files: "a/*.csv" }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
