import json
import sys

for l in sys.stdin:
    if l.startswith('{'):
        r = json.loads(l)
        print(r['lemma'], r['model'], r['status'], 'expected', r['expected'], '|', r['objects'], '|', (r['case'] or '')[:100], '|', r['reason'][:300])
    else:
        print(l, end='')
