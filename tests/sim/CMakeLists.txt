sieve_add_test(sim_test env_test.cc expert_test.cc LIBS sieve_sim)
