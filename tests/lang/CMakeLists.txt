sieve_add_test(lang_parser_test preference_parser_test.cc phrasings_test.cc LIBS sieve_lang ZLIB::ZLIB)
# The WordNet lexicon (lang/lexicon_wordnet.inc) is what scripts/wordnet_lexicon.py makes from
# Debian's wordnet-base; skips (77) where the database is not installed.
find_program(LEXICON_PYTHON python3)
if(LEXICON_PYTHON)
  add_test(NAME lexicon_wordnet
           COMMAND ${LEXICON_PYTHON} ${SIEVE_SOURCE_DIR}/scripts/wordnet_lexicon.py --check ${SIEVE_SOURCE_DIR}/lang/lexicon_wordnet.inc)
  set_tests_properties(lexicon_wordnet PROPERTIES SKIP_RETURN_CODE 77)
endif()
