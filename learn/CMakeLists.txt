# sieve_learn: the learners (BC, pruning-aware GRPO, multi-objective stage II) and the
# evaluation grid with the papers' metrics. Joins sim and policy; neither knows the other.
file(GLOB SIEVE_LEARN_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(sieve_learn ${SIEVE_LEARN_SOURCES})
target_include_directories(sieve_learn PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sieve_learn PUBLIC sieve_common sieve_sim sieve_lang nlohmann_json::nlohmann_json
                      PRIVATE ${OpenCV_LIBS} spdlog::spdlog)
if(TARGET sieve_policy)
  target_link_libraries(sieve_learn PUBLIC sieve_policy)
endif()
