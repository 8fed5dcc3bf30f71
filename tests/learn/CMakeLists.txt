sieve_add_test(learn_test linear_support_test.cc learn_test.cc report_test.cc stage2_test.cc LIBS sieve_learn sieve_image)
