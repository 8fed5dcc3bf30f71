// RAII owners for MuJoCo's model and data, scene loading with readable errors, and the error
// hooks that turn mju_error into a C++ exception instead of exiting the process.
#pragma once
#include <mujoco/mujoco.h>

#include <memory>
#include <stdexcept>
#include <string>

namespace sieve::sim {

// Thrown when MuJoCo reports an error (mju_error) or a scene fails to load.
struct MujocoError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Installs mju_user_error (throws MujocoError) and mju_user_warning (logs). Idempotent and
// thread-safe; called by every entry point that loads a model.
void install_mujoco_hooks();

struct ModelDeleter {
  void operator()(mjModel* m) const { mj_deleteModel(m); }
};
struct DataDeleter {
  void operator()(mjData* d) const { mj_deleteData(d); }
};
using ModelPtr = std::unique_ptr<mjModel, ModelDeleter>;
using DataPtr = std::unique_ptr<mjData, DataDeleter>;

// Compiles an MJCF file; throws MujocoError with MuJoCo's message and the path on failure.
ModelPtr load_model(const std::string& path);

// Id lookups that throw MujocoError naming the missing object (scene/code mismatch).
int require_id(const mjModel* m, mjtObj type, const std::string& name);

}  // namespace sieve::sim
