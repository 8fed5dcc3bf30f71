# sieve_sim: the MuJoCo benchmark — scenes, tasks, experts, rewards, perturbations, OSMesa
# rendering, parallel episode running and the demonstration file format.
add_library(sieve_sim
  mujoco_util.cc render.cc render_process.cc perturb.cc env.cc tasks_common.cc tasks_mw8.cc tasks_goal.cc
  demos.cc runner.cc)
target_include_directories(sieve_sim PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sieve_sim PUBLIC mujoco::mujoco sieve_common Threads::Threads
                      PRIVATE PkgConfig::OSMESA spdlog::spdlog)
