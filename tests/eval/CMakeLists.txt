# The evaluation protocol: metrics against the reference's test vectors, the grid's cells and
# aggregation, resuming, lazy frames. (The tiny policy fixture is the learners' own, so the
# test links sieve_learn for tests/learn/fixtures.h.)
sieve_add_test(eval_test metrics_test.cc eval_test.cc LIBS sieve_eval sieve_learn)
# The remote-policy client's URL, header and action-map parsing and the server's allowlist.
sieve_add_test(remote_policy_test remote_policy_test.cc LIBS sieve_eval sieve_server)
