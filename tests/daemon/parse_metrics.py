#!/usr/bin/python3
# Parses a Prometheus text exposition on stdin with the Python client's own parser (an
# independent reading of the format) and prints its samples as JSON lines:
#   {"family": ..., "type": ..., "name": ..., "labels": {...}, "value": ...}
# A malformed exposition makes the parser raise: non-zero exit.
import json
import math
import sys

from prometheus_client.parser import text_string_to_metric_families

for family in text_string_to_metric_families(sys.stdin.read()):
    for s in family.samples:
        v = s.value
        print(json.dumps({"family": family.name, "type": family.type, "name": s.name, "labels": s.labels,
                          "value": "+Inf" if math.isinf(v) and v > 0 else v}))
