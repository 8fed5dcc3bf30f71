sieve_add_test(common_test binio_test.cc LIBS sieve_common)
