#!/usr/bin/env python3
"""The headline table of docs/study/README.md from the reports' results.csv: per report, the GPU time
to RMSE 1/510 and 1e-4 (first crossing along each main polyline, coarse to fine, interpolated
log-log; the best polyline of each path) and the smallest RMSE of each path.

Usage: python3 docs/study-headline.py docs/study REPORT [REPORT ...]
"""
import csv, math, sys, os
MAIN = {'raycast': ['hardware, LUT 4096', 'manual, LUT 4096'],
        'slice': ['object-aligned, RGBA32F, K 1024', 'object-aligned, RGBA32F, K 1024, manual',
                  'object-step, RGBA32F, K 1024', 'object-step, RGBA32F, K 1024, manual',
                  'view-aligned, RGBA32F, K 1024']}
def time_to(rows, target):
    # rows coarse to fine (as listed); first crossing, log-log interpolation
    prev = None
    for r in rows:
        t, e = float(r['gpu_ms_median']), float(r['rmse'])
        if e <= target:
            if prev is None: return t
            t0, e0 = prev
            if e0 == e: return t
            f = (math.log(target) - math.log(e0)) / (math.log(e) - math.log(e0))
            return math.exp(math.log(t0) + f * (math.log(t) - math.log(t0)))
        prev = (t, e)
    return None
def fmt(v):
    if v is None: return 'none'
    return f'{v:.1f}' if v < 100 else f'{v:.0f}'
root = sys.argv[1]
for name in sys.argv[2:]:
    p = os.path.join(root, name, 'results.csv')
    if not os.path.exists(p): print(name, 'missing'); continue
    rows = list(csv.DictReader(open(p)))
    out = []
    for target in (1/510, 1e-4):
        cells = []
        for m in ('raycast', 'slice'):
            best = None
            for s in MAIN[m]:
                pl = [r for r in rows if r['method'] == m and r['setting'] == s]
                t = time_to(pl, target)
                if t is not None and (best is None or t < best): best = t
            cells.append(fmt(best))
        out.append(' / '.join(cells))
    smallest = []
    for m in ('raycast', 'slice'):
        es = [float(r['rmse']) for r in rows if r['method'] == m and any(r['setting'] == s for s in MAIN[m])]
        smallest.append(f'{min(es):.1e}' if es else 'none')
    out.append(' / '.join(smallest))
    print(f"| `{name}` | " + ' | '.join(out) + ' |')
