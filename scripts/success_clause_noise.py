#!/usr/bin/env python3
"""How often two evaluations pass "no word's success lower by more than one point".

Draws the success counts of the shipped policy (its rates per preference word) and of a
candidate whose true rate is higher by `gain` points on every word, both binomial, independent,
n episodes per word, and prints the fraction of trials in which the candidate is no more than one
point lower on all five words (setting B's success clause, docs/learning.md). Independent
draws are the noisiest case: evaluations that share test seeds are correlated and pass more often.
Usage: success_clause_noise.py [rates...]  (default: the shipped policy's five, 280 episodes each)
"""
import random
import sys

rates = [float(x) for x in sys.argv[1:]] or [0.886, 0.929, 0.936, 0.943, 0.929]
random.seed(1)


def count(n, p):
    return sum(random.random() < p for _ in range(n))


for n, trials in ((280, 5000), (700, 3000)):
    for gain in (0.0, 0.01, 0.02, 0.03):
        ok = 0
        for _ in range(trials):
            ok += all((count(n, min(p + gain, 0.999)) - count(n, p)) / n >= -0.01 for p in rates)
        print(f"{n} episodes per word, true gain {round(100 * gain)} points: passes {ok / trials:.3f} of {trials}", flush=True)
