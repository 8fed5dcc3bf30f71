# sieve_lang: language to preference — splits a command into the task instruction and a
# weight vector over (efficiency, safety). Standard library only.
add_library(sieve_lang preference_parser.cc)
target_include_directories(sieve_lang PUBLIC ${CMAKE_SOURCE_DIR})
