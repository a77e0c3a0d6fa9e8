# args: --set algned.samples=3 --set params.k=2 --set aligned.samples=x --set oops
params:
  n: 3
stages:
  demos:
    kind: load_demos
    params: { files: "a/*.csv" }
  aligned:
    kind: align
    inputs: { demos: demos/demos }
