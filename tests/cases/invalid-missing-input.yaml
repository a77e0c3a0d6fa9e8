stages:
  aligned:
    kind: align
    params: { samples: 10 }
