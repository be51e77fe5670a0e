# Seed §5.3: case 3 with the classical switching lambda (5.10), for the
# chattering comparison against nsb_case3 (sigmoid (5.11)).
base: nsb_case3
description: "case 3 with the switching lambda (5.10): chattering (seed §5.3)"
controller:
  lambda_type: switch
