# Policy tests: per-layer finite differences, whole-model finite differences, the PyTorch
# reference (golden file in reference/, generator beside it), optimiser, checkpoints.
sieve_add_test(policy_layers_test layers_test.cc LIBS sieve_policy)
sieve_add_test(policy_model_test policy_test.cc LIBS sieve_policy)
sieve_add_test(policy_reference_test reference_test.cc LIBS sieve_policy)
sieve_add_test(policy_optim_test optim_test.cc LIBS sieve_policy)
sieve_add_test(policy_checkpoint_test checkpoint_test.cc LIBS sieve_policy)
