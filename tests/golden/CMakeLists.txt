# The cross-machine check: hashes of a frame of every task, a 56-episode evaluation of the
# shipped policy, 200 BC steps and 2 GRPO iterations against tests/golden/golden.json.
sieve_add_test(golden_test golden_test.cc LIBS sieve_learn sieve_eval)
