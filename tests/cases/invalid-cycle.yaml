stages:
  a:
    kind: align
    inputs: { demos: c/demos }
  b:
    kind: align
    inputs: { demos: a/demos }
  c:
    kind: align
    inputs: { demos: b/demos }
