// The goal suite: one tabletop (sim/scenes/goal/tabletop.xml) and six instructions. Every
// task resets the scene identically for a seed (the layout stream is keyed by the scene), so
// the image alone cannot tell which instruction is being followed.
#include <cmath>

#include "sim/task_base.h"

namespace sieve::sim {

constexpr double kGoalButtonDepth = 0.01;
constexpr double kGoalPlateRadius = 0.04;
constexpr double kGoalDrawerOpen = 0.12;
constexpr double kGoalDrawerClosed = 0.02;

namespace {

enum class GoalKind { kPressRed, kPressBlue, kRedToPlate, kBlueToPlate, kOpenDrawer, kCloseDrawer };

struct GoalSpec {
  const char* name;
  GoalKind kind;
  std::vector<std::string> instructions;
};

const std::vector<GoalSpec>& goal_specs() {
  static const std::vector<GoalSpec> specs = {
      {"goal-press-red", GoalKind::kPressRed,
       {"press the red button", "push the red button", "hit the red button"}},
      {"goal-press-blue", GoalKind::kPressBlue,
       {"press the blue button", "push the blue button", "hit the blue button"}},
      {"goal-red-to-plate", GoalKind::kRedToPlate,
       {"put the red block on the plate", "push the red block onto the plate",
        "move the red block to the plate"}},
      {"goal-blue-to-plate", GoalKind::kBlueToPlate,
       {"put the blue block on the plate", "push the blue block onto the plate",
        "move the blue block to the plate"}},
      {"goal-open-drawer", GoalKind::kOpenDrawer,
       {"open the drawer", "pull the drawer open", "pull out the drawer"}},
      {"goal-close-drawer", GoalKind::kCloseDrawer,
       {"close the drawer", "push the drawer shut", "shut the drawer"}},
  };
  return specs;
}

class GoalTask : public TaskBase {
 public:
  explicit GoalTask(const GoalSpec& s)
      : TaskBase(s.name, "goal", "goal/tabletop.xml", s.instructions, 200, {0, 0.45, 0.2}),
        kind_(s.kind) {}

  void bind(const mjModel* m) override {
    btn_base_[0] = body(m, "button_red_base");
    btn_base_[1] = body(m, "button_blue_base");
    btn_[0] = body(m, "button_red");
    btn_[1] = body(m, "button_blue");
    btn_q_[0] = qpos_of(m, "button_red");
    btn_q_[1] = qpos_of(m, "button_blue");
    block_[0] = body(m, "block_red");
    block_[1] = body(m, "block_blue");
    block_q_[0] = qpos_of(m, "block_red");
    block_q_[1] = qpos_of(m, "block_blue");
    plate_ = body(m, "plate");
    cabinet_ = body(m, "cabinet");
    drawer_q_ = qpos_of(m, "drawer");
    handle_ = site(m, "handle");
  }

  // Shared by all six tasks: draws the same numbers in the same order.
  void reset(mjModel* m, mjData* d, Rng& rng, double shift) const override {
    bool swap_buttons = rng() & 1;
    bool swap_blocks = rng() & 1;
    const double bx[2] = {-0.2, 0.2}, kx[2] = {-0.15, 0.15};
    for (int i = 0; i < 2; ++i) {
      int slot = swap_buttons ? 1 - i : i;
      set_body_xy(m, btn_base_[i], sample_range(rng, bx[slot] - 0.03, bx[slot] + 0.03, shift),
                  sample_range(rng, 0.78, 0.82, shift));
    }
    for (int i = 0; i < 2; ++i) {
      int slot = swap_blocks ? 1 - i : i;
      d->qpos[block_q_[i] + 0] = sample_range(rng, kx[slot] - 0.025, kx[slot] + 0.025, shift);
      d->qpos[block_q_[i] + 1] = sample_range(rng, 0.50, 0.54, shift);
      d->qpos[block_q_[i] + 2] = 0.022;
    }
    set_body_xy(m, plate_, sample_range(rng, -0.03, 0.03, shift), sample_range(rng, 0.60, 0.64, shift));
    set_body_xy(m, cabinet_, sample_range(rng, -0.03, 0.03, shift), 0.92);
    d->qpos[drawer_q_] = uniform(rng, 0.06, 0.08);
  }

  int colour() const {
    return (kind_ == GoalKind::kPressBlue || kind_ == GoalKind::kBlueToPlate) ? 1 : 0;
  }
  double plate_distance(const mjData* d) const {
    return norm_xy(body_pos(d, block_[colour()]) - body_pos(d, plate_));
  }

  double progress(const mjModel*, const mjData* d) const override {
    switch (kind_) {
      case GoalKind::kPressRed:
      case GoalKind::kPressBlue:
        return clamp01(d->qpos[btn_q_[colour()]] / kGoalButtonDepth);
      case GoalKind::kRedToPlate:
      case GoalKind::kBlueToPlate:
        return clamp01(1.0 - (plate_distance(d) - kGoalPlateRadius) / 0.15);
      case GoalKind::kOpenDrawer:
        return clamp01(d->qpos[drawer_q_] / kGoalDrawerOpen);
      case GoalKind::kCloseDrawer:
        return clamp01((0.14 - d->qpos[drawer_q_]) / (0.14 - kGoalDrawerClosed));
    }
    return 0;
  }

  bool success(const mjModel*, const mjData* d) const override {
    switch (kind_) {
      case GoalKind::kPressRed:
      case GoalKind::kPressBlue:
        return d->qpos[btn_q_[colour()]] >= kGoalButtonDepth;
      case GoalKind::kRedToPlate:
      case GoalKind::kBlueToPlate:
        return plate_distance(d) <= kGoalPlateRadius;
      case GoalKind::kOpenDrawer:
        return d->qpos[drawer_q_] >= kGoalDrawerOpen;
      case GoalKind::kCloseDrawer:
        return d->qpos[drawer_q_] <= kGoalDrawerClosed;
    }
    return false;
  }

  Vec3 reach_point(const mjModel*, const mjData* d) const override {
    switch (kind_) {
      case GoalKind::kPressRed:
      case GoalKind::kPressBlue:
        return body_pos(d, btn_[colour()]);
      case GoalKind::kRedToPlate:
      case GoalKind::kBlueToPlate:
        return body_pos(d, block_[colour()]);
      default:
        return site_pos(d, handle_);
    }
  }

  Action expert(const ExpertView& v, ExpertMemory& mem) const override {
    switch (kind_) {
      case GoalKind::kPressRed:
      case GoalKind::kPressBlue: {
        Vec3 cap = body_pos(v.d, btn_[colour()]);  // cap centre; its top is 0.01 higher
        if (mem.phase == 0) {
          Vec3 above{cap[0], cap[1], cap[2] + 0.07};
          if (norm_xy(v.tcp - above) < 0.008) mem.phase = 1;
          return act(toward(v.tcp, above, 25), 1);
        }
        return act(toward(v.tcp, {cap[0], cap[1], cap[2] - 0.02}, 25), 1);
      }
      case GoalKind::kRedToPlate:
      case GoalKind::kBlueToPlate:
        return push_block_expert(v, mem, body_pos(v.d, block_[colour()]), body_pos(v.d, plate_));
      case GoalKind::kOpenDrawer:
        return drawer_expert(v, mem, site_pos(v.d, handle_), true);
      case GoalKind::kCloseDrawer:
        return drawer_expert(v, mem, site_pos(v.d, handle_), false);
    }
    return {0, 0, 0, 0};
  }

 private:
  GoalKind kind_;
  int btn_base_[2] = {-1, -1}, btn_[2] = {-1, -1}, btn_q_[2] = {-1, -1};
  int block_[2] = {-1, -1}, block_q_[2] = {-1, -1};
  int plate_ = -1, cabinet_ = -1, drawer_q_ = -1, handle_ = -1;
};

}  // namespace

Action push_block_expert(const ExpertView& v, ExpertMemory& mem, Vec3 block, Vec3 goal) {
  Vec3 to_goal = goal - block;
  double dist = norm_xy(to_goal);
  Vec3 dir = dist > 1e-6 ? Vec3{to_goal[0] / dist, to_goal[1] / dist, 0} : Vec3{1, 0, 0};
  Vec3 behind{block[0] - 0.055 * dir[0], block[1] - 0.055 * dir[1], 0.02};
  // Sideways distance of the fingers from the line through the block towards the goal.
  Vec3 rel = v.tcp - block;
  double lateral = std::fabs(rel[0] * dir[1] - rel[1] * dir[0]);
  switch (mem.phase) {
    case 0: {  // above the pushing point
      Vec3 above{behind[0], behind[1], 0.08};
      if (norm_xy(v.tcp - above) < 0.01) mem.phase = 1;
      return make_action(toward(v.tcp, above, 25), 1);
    }
    case 1:  // down to the table behind the block
      if (std::fabs(v.tcp[2] - behind[2]) < 0.006) mem.phase = 2;
      return make_action(toward(v.tcp, behind, 25), 1);
    case 2: {  // push through the block's centre towards the goal
      if (lateral > 0.025) mem.phase = 3;
      Vec3 aim{block[0] + 0.03 * dir[0], block[1] + 0.03 * dir[1], 0.02};
      return make_action(toward(v.tcp, aim, 12), 1);
    }
    default:  // lost the block: rise and approach again
      if (v.tcp[2] > 0.07) mem.phase = 0;
      return make_action(toward(v.tcp, {v.tcp[0], v.tcp[1], 0.09}, 25), 1);
  }
}

std::unique_ptr<Task> make_goal_task(const std::string& name) {
  for (const auto& s : goal_specs())
    if (name == s.name) return std::make_unique<GoalTask>(s);
  return nullptr;
}

}  // namespace sieve::sim
