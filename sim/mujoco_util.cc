// RAII owners of MuJoCo's model and data, scene loading and the error hooks. See mujoco_util.h.
#include "sim/mujoco_util.h"

#include <spdlog/spdlog.h>

#include <mutex>

namespace sieve::sim {

namespace {
void on_error(const char* msg) { throw MujocoError(std::string("MuJoCo error: ") + msg); }
void on_warning(const char* msg) { spdlog::warn("MuJoCo warning: {}", msg); }
}  // namespace

void install_mujoco_hooks() {
  static std::once_flag once;
  std::call_once(once, [] {
    mju_user_error = on_error;
    mju_user_warning = on_warning;
  });
}

ModelPtr load_model(const std::string& path) {
  install_mujoco_hooks();
  char err[1024] = {0};
  mjModel* m = mj_loadXML(path.c_str(), nullptr, err, sizeof(err));
  if (!m) throw MujocoError("cannot load scene '" + path + "': " + err);
  return ModelPtr(m);
}

int require_id(const mjModel* m, mjtObj type, const std::string& name) {
  int id = mj_name2id(m, type, name.c_str());
  if (id < 0) throw MujocoError("scene has no " + std::string(mju_type2Str(type)) + " '" + name + "'");
  return id;
}

}  // namespace sieve::sim
