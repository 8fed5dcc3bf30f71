// Internal helpers for task implementations (not part of the public sim interface).
#pragma once
#include <algorithm>
#include <string>

#include "sim/mujoco_util.h"
#include "sim/task.h"

namespace sieve::sim {

inline Action make_action(Vec3 delta, double grip) {
  return {static_cast<float>(delta[0]), static_cast<float>(delta[1]), static_cast<float>(delta[2]),
          static_cast<float>(grip)};
}

class TaskBase : public Task {
 public:
  TaskBase(std::string name, std::string suite, std::string scene,
           std::vector<std::string> instructions, int horizon, Vec3 hand_init)
      : name_(std::move(name)),
        suite_(std::move(suite)),
        scene_(std::move(scene)),
        instructions_(std::move(instructions)),
        horizon_(horizon),
        hand_init_(hand_init) {}
  std::string name() const override { return name_; }
  std::string suite() const override { return suite_; }
  std::string scene() const override { return scene_; }
  std::vector<std::string> instructions() const override { return instructions_; }
  int horizon() const override { return horizon_; }
  Vec3 hand_init() const override { return hand_init_; }

 protected:
  static int body(const mjModel* m, const char* n) { return require_id(m, mjOBJ_BODY, n); }
  static int site(const mjModel* m, const char* n) { return require_id(m, mjOBJ_SITE, n); }
  static int qpos_of(const mjModel* m, const char* joint) {
    return m->jnt_qposadr[require_id(m, mjOBJ_JOINT, joint)];
  }
  static void set_body_xy(mjModel* m, int b, double x, double y) {
    m->body_pos[3 * b] = x;
    m->body_pos[3 * b + 1] = y;
  }
  static double clamp01(double v) { return std::min(1.0, std::max(0.0, v)); }
  static Action act(Vec3 delta, double grip) { return make_action(delta, grip); }

 private:
  std::string name_, suite_, scene_;
  std::vector<std::string> instructions_;
  int horizon_;
  Vec3 hand_init_;
};

// Expert building blocks shared by both suites.
// Pull/push a drawer by its bar handle with closed fingers; `open` pulls, else pushes.
Action drawer_expert(const ExpertView& v, ExpertMemory& mem, Vec3 handle, bool open);
// Push a block lying on the table towards goal (xy) with closed fingers.
Action push_block_expert(const ExpertView& v, ExpertMemory& mem, Vec3 block, Vec3 goal);

}  // namespace sieve::sim
