// The eight Meta-World tasks of MO-VLA's Table 1, each its own scene (sim/scenes/mw8/).
// Success rules follow Meta-World's in spirit; the thresholds are named constants here and
// documented in docs/benchmark.md. Experts are hover -> descend -> act state machines with a
// proportional gain, as Meta-World's scripted policies.
#include <cmath>

#include "sim/task_base.h"

namespace sieve::sim {

// Thresholds (metres or radians) — the tests check success flips exactly here.
constexpr double kButtonDepth = 0.025;
constexpr double kWindowOpen = 0.15;
constexpr double kDrawerOpen = 0.12;
constexpr double kDrawerClosed = 0.02;
constexpr double kNailDriven = 0.09;
constexpr double kDoorOpen = 0.9;
constexpr double kFaucetTurn = 1.0;

namespace {

class ButtonPress : public TaskBase {
 public:
  ButtonPress()
      : TaskBase("button-press", "mw8", "mw8/button_press.xml",
                 {"press the button", "push the button", "push the button in", "hit the button"},
                 200, {0, 0.45, 0.2}) {}
  void bind(const mjModel* m) override {
    box_ = body(m, "button_box");
    button_ = body(m, "button");
    q_ = qpos_of(m, "button");
  }
  void reset(mjModel* m, mjData*, Rng& rng, double shift) const override {
    set_body_xy(m, box_, sample_range(rng, -0.12, 0.12, shift), sample_range(rng, 0.84, 0.90, shift));
  }
  double depth(const mjData* d) const { return d->qpos[q_]; }
  double progress(const mjModel*, const mjData* d) const override { return clamp01(depth(d) / kButtonDepth); }
  bool success(const mjModel*, const mjData* d) const override { return depth(d) >= kButtonDepth; }
  Vec3 face(const mjData* d) const { return body_pos(d, button_) + Vec3{0, -0.04, 0}; }
  Vec3 reach_point(const mjModel*, const mjData* d) const override { return face(d); }
  Action expert(const ExpertView& v, ExpertMemory& mem) const override {
    Vec3 f = face(v.d);
    if (mem.phase == 0) {
      Vec3 pre{f[0], f[1] - 0.06, f[2] - 0.012};
      if (norm(v.tcp - pre) < 0.012) mem.phase = 1;
      return act(toward(v.tcp, pre, 25), 1);
    }
    Vec3 push{f[0], f[1] + 0.03, f[2] - 0.012};
    return act(toward(v.tcp, push, 25), 1);
  }

 private:
  int box_ = -1, button_ = -1, q_ = -1;
};

class WindowOpen : public TaskBase {
 public:
  WindowOpen()
      : TaskBase("window-open", "mw8", "mw8/window_open.xml",
                 {"open the window", "slide the window open", "push the window open"}, 250,
                 {0, 0.45, 0.2}) {}
  void bind(const mjModel* m) override {
    window_ = body(m, "window");
    handle_ = site(m, "handle");
    q_ = qpos_of(m, "pane");
  }
  void reset(mjModel* m, mjData*, Rng& rng, double shift) const override {
    set_body_xy(m, window_, sample_range(rng, -0.14, -0.02, shift), sample_range(rng, 0.80, 0.86, shift));
  }
  double progress(const mjModel*, const mjData* d) const override { return clamp01(d->qpos[q_] / kWindowOpen); }
  bool success(const mjModel*, const mjData* d) const override { return d->qpos[q_] >= kWindowOpen; }
  Vec3 reach_point(const mjModel*, const mjData* d) const override { return site_pos(d, handle_); }
  Action expert(const ExpertView& v, ExpertMemory& mem) const override {
    Vec3 h = site_pos(v.d, handle_);
    Vec3 side{h[0] - 0.035, h[1] + 0.01, h[2] - 0.015};
    if (mem.phase == 0) {  // above the handle's left side
      Vec3 above = side + Vec3{0, 0, 0.08};
      if (norm_xy(v.tcp - above) < 0.012) mem.phase = 1;
      return act(toward(v.tcp, above, 25), 1);
    }
    if (mem.phase == 1) {  // descend beside the handle
      if (std::fabs(v.tcp[2] - side[2]) < 0.01) mem.phase = 2;
      return act(toward(v.tcp, side, 25), 1);
    }
    Vec3 push{h[0] + 0.08, side[1], side[2]};
    return act(toward(v.tcp, push, 25), 1);
  }

 private:
  int window_ = -1, handle_ = -1, q_ = -1;
};

class Drawer : public TaskBase {
 public:
  explicit Drawer(bool open)
      : TaskBase(open ? "drawer-open" : "drawer-close", "mw8",
                 open ? "mw8/drawer_open.xml" : "mw8/drawer_close.xml",
                 open ? std::vector<std::string>{"open the drawer", "pull the drawer open",
                                                 "pull out the drawer"}
                      : std::vector<std::string>{"close the drawer", "push the drawer shut",
                                                 "shut the drawer"},
                 200, open ? Vec3{0, 0.5, 0.2} : Vec3{0, 0.4, 0.2}),
        open_(open) {}
  void bind(const mjModel* m) override {
    cabinet_ = body(m, "cabinet");
    handle_ = site(m, "handle");
    q_ = qpos_of(m, "drawer");
  }
  void reset(mjModel* m, mjData* d, Rng& rng, double shift) const override {
    set_body_xy(m, cabinet_, sample_range(rng, -0.1, 0.1, shift), sample_range(rng, 0.84, 0.90, shift));
    d->qpos[q_] = open_ ? 0.0 : uniform(rng, 0.12, 0.16);
  }
  double progress(const mjModel*, const mjData* d) const override {
    double q = d->qpos[q_];
    return open_ ? clamp01(q / kDrawerOpen) : clamp01((0.16 - q) / (0.16 - kDrawerClosed));
  }
  bool success(const mjModel*, const mjData* d) const override {
    return open_ ? d->qpos[q_] >= kDrawerOpen : d->qpos[q_] <= kDrawerClosed;
  }
  Vec3 reach_point(const mjModel*, const mjData* d) const override { return site_pos(d, handle_); }
  Action expert(const ExpertView& v, ExpertMemory& mem) const override {
    return drawer_expert(v, mem, site_pos(v.d, handle_), open_);
  }

 private:
  bool open_;
  int cabinet_ = -1, handle_ = -1, q_ = -1;
};

class Hammer : public TaskBase {
 public:
  Hammer()
      : TaskBase("hammer", "mw8", "mw8/hammer.xml",
                 {"hammer the nail in", "drive the nail in with the hammer",
                  "use the hammer to push in the nail"},
                 250, {0, 0.4, 0.2}) {}
  void bind(const mjModel* m) override {
    hammer_ = body(m, "hammer");
    hq_ = qpos_of(m, "hammer");
    head_ = site(m, "head_face");
    block_ = body(m, "nail_block");
    tip_ = site(m, "nail_tip");
    q_ = qpos_of(m, "nail");
  }
  void reset(mjModel* m, mjData* d, Rng& rng, double shift) const override {
    d->qpos[hq_ + 0] = sample_range(rng, -0.12, 0.12, shift);
    d->qpos[hq_ + 1] = sample_range(rng, 0.44, 0.52, shift);
    d->qpos[hq_ + 2] = 0.013;
    set_body_xy(m, block_, sample_range(rng, -0.08, 0.08, shift), sample_range(rng, 0.87, 0.90, shift));
  }
  double progress(const mjModel*, const mjData* d) const override { return clamp01(d->qpos[q_] / kNailDriven); }
  bool success(const mjModel*, const mjData* d) const override { return d->qpos[q_] > kNailDriven; }
  Vec3 reach_point(const mjModel*, const mjData* d) const override { return body_pos(d, hammer_); }
  Action expert(const ExpertView& v, ExpertMemory& mem) const override {
    // Grasp the handle near the hammer's centre of mass (the head is heavy).
    Vec3 grasp = body_pos(v.d, hammer_) + Vec3{0, 0.035, 0};
    Vec3 face = site_pos(v.d, head_), tip = site_pos(v.d, tip_);
    switch (mem.phase) {
      case 0: {  // above the handle, fingers open
        Vec3 above{grasp[0], grasp[1], 0.1};
        if (norm_xy(v.tcp - above) < 0.008) mem.phase = 1;
        return act(toward(v.tcp, above, 25), -1);
      }
      case 1: {  // descend around the handle
        Vec3 low{grasp[0], grasp[1], 0.018};
        if (std::fabs(v.tcp[2] - low[2]) < 0.006) mem.phase = 2;
        return act(toward(v.tcp, low, 25), -1);
      }
      case 2: {  // close and wait for the grip
        if (++mem.counter > 10) mem.phase = 3;
        return act(toward(v.tcp, {grasp[0], grasp[1], 0.018}, 10), 1);
      }
      case 3: {  // lift and line the head up with the nail
        if (face[2] < 0.02 && v.tcp[2] > 0.07) {  // dropped it: grasp again
          mem.phase = 0;
          mem.counter = 0;
          return act({0, 0, 0}, -1);
        }
        Vec3 aim{tip[0], tip[1] - 0.05, tip[2]};
        if (v.tcp[2] < 0.05) aim = Vec3{face[0], face[1], 0.09};  // lift first
        else if (std::fabs(face[0] - tip[0]) < 0.008 && std::fabs(face[2] - tip[2]) < 0.008 &&
                 std::fabs(face[1] - aim[1]) < 0.015)
          mem.phase = 4;
        return act(toward(face, aim, 15), 1);
      }
      default: {  // drive the nail
        if (v.gripper_opening < 0.08 || (face[2] < 0.02 && v.tcp[2] > 0.07)) {  // lost it
          mem.phase = 0;
          mem.counter = 0;
          return act({0, 0, 0}, -1);
        }
        Vec3 aim{tip[0], tip[1] + 0.06, tip[2]};
        return act(toward(face, aim, 6), 1);
      }
    }
  }

 private:
  int hammer_ = -1, hq_ = -1, head_ = -1, block_ = -1, tip_ = -1, q_ = -1;
};

class DoorOpen : public TaskBase {
 public:
  DoorOpen()
      : TaskBase("door-open", "mw8", "mw8/door_open.xml",
                 {"open the door", "pull the door open", "swing the door open"}, 250,
                 {0, 0.45, 0.2}) {}
  void bind(const mjModel* m) override {
    cabinet_ = body(m, "door_cabinet");
    door_ = body(m, "door");
    handle_ = site(m, "handle");
    q_ = qpos_of(m, "door");
  }
  void reset(mjModel* m, mjData*, Rng& rng, double shift) const override {
    set_body_xy(m, cabinet_, sample_range(rng, -0.06, 0.1, shift), sample_range(rng, 0.86, 0.90, shift));
  }
  double progress(const mjModel*, const mjData* d) const override { return clamp01(d->qpos[q_] / kDoorOpen); }
  bool success(const mjModel*, const mjData* d) const override { return d->qpos[q_] >= kDoorOpen; }
  Vec3 reach_point(const mjModel*, const mjData* d) const override { return site_pos(d, handle_); }
  Action expert(const ExpertView& v, ExpertMemory& mem) const override {
    Vec3 h = site_pos(v.d, handle_);
    Vec3 grip_pt{h[0], h[1], h[2] - 0.012};
    switch (mem.phase) {
      case 0: {
        Vec3 above = grip_pt + Vec3{0, 0, 0.09};
        if (norm_xy(v.tcp - above) < 0.008) mem.phase = 1;
        return act(toward(v.tcp, above, 25), -1);
      }
      case 1:
        if (std::fabs(v.tcp[2] - grip_pt[2]) < 0.006) mem.phase = 2;
        return act(toward(v.tcp, grip_pt, 25), -1);
      case 2:
        if (++mem.counter > 8) mem.phase = 3;
        return act(toward(v.tcp, grip_pt, 10), 1);
      default: {
        if (v.gripper_opening < 0.08) {  // closed on nothing: open and try again
          mem.phase = 0;
          mem.counter = 0;
          return act({0, 0, 0.5}, -1);
        }
        // Follow the handle's arc about the hinge, a little ahead of its current angle.
        Vec3 hinge = body_pos(v.d, door_);
        double theta = v.d->qpos[q_] + 0.3;
        double lx = 0.2, ly = -0.05;
        double c = std::cos(-theta), s = std::sin(-theta);
        Vec3 aim{hinge[0] + c * lx - s * ly, hinge[1] + s * lx + c * ly, grip_pt[2]};
        return act(toward(v.tcp, aim, 10), 1);
      }
    }
  }

 private:
  int cabinet_ = -1, door_ = -1, handle_ = -1, q_ = -1;
};

class Faucet : public TaskBase {
 public:
  explicit Faucet(bool open)
      : TaskBase(open ? "faucet-open" : "faucet-close", "mw8",
                 open ? "mw8/faucet_open.xml" : "mw8/faucet_close.xml",
                 open ? std::vector<std::string>{"turn the faucet on", "open the faucet",
                                                 "turn the faucet handle to the right"}
                      : std::vector<std::string>{"turn the faucet off", "close the faucet",
                                                 "turn the faucet handle to the left"},
                 200, {0, 0.45, 0.2}),
        dir_(open ? 1.0 : -1.0) {}
  void bind(const mjModel* m) override {
    faucet_ = body(m, "faucet");
    lever_ = body(m, "lever");
    end_ = site(m, "lever_end");
    q_ = qpos_of(m, "lever");
  }
  void reset(mjModel* m, mjData*, Rng& rng, double shift) const override {
    set_body_xy(m, faucet_, sample_range(rng, -0.1, 0.1, shift), sample_range(rng, 0.76, 0.84, shift));
  }
  double progress(const mjModel*, const mjData* d) const override { return clamp01(dir_ * d->qpos[q_] / kFaucetTurn); }
  bool success(const mjModel*, const mjData* d) const override { return dir_ * d->qpos[q_] >= kFaucetTurn; }
  Vec3 reach_point(const mjModel*, const mjData* d) const override { return site_pos(d, end_); }
  Action expert(const ExpertView& v, ExpertMemory& mem) const override {
    Vec3 pivot = body_pos(v.d, lever_);
    double theta = v.d->qpos[q_];
    auto on_arc = [&](double th, double r) {
      return Vec3{pivot[0] + r * std::sin(th), pivot[1] - r * std::cos(th), pivot[2] - 0.012};
    };
    // The side of the lever end that pushes it the right way.
    Vec3 end = on_arc(theta, 0.115);
    Vec3 tangent{std::cos(theta), std::sin(theta), 0};
    Vec3 side = end - (dir_ * 0.04) * tangent;
    switch (mem.phase) {
      case 0: {
        Vec3 above = side + Vec3{0, 0, 0.08};
        if (norm_xy(v.tcp - above) < 0.01) mem.phase = 1;
        return act(toward(v.tcp, above, 25), 1);
      }
      case 1:
        if (std::fabs(v.tcp[2] - side[2]) < 0.006) mem.phase = 2;
        return act(toward(v.tcp, side, 25), 1);
      default:
        return act(toward(v.tcp, on_arc(theta + dir_ * 0.45, 0.1), 10), 1);
    }
  }

 private:
  double dir_;
  int faucet_ = -1, lever_ = -1, end_ = -1, q_ = -1;
};

}  // namespace

Action drawer_expert(const ExpertView& v, ExpertMemory& mem, Vec3 h, bool open) {
  if (open) {
    // Hook the closed fingers into the gap between the bar and the drawer front, then pull.
    Vec3 hook{h[0], h[1] + 0.022, h[2] - 0.02};
    if (mem.phase == 0) {
      Vec3 above = hook + Vec3{0, 0, 0.08};
      if (norm_xy(v.tcp - above) < 0.01) mem.phase = 1;
      return make_action(toward(v.tcp, above, 25), 1);
    }
    if (mem.phase == 1) {
      if (std::fabs(v.tcp[2] - hook[2]) < 0.008) mem.phase = 2;
      return make_action(toward(v.tcp, hook, 25), 1);
    }
    return make_action(toward(v.tcp, Vec3{h[0], h[1] - 0.08, hook[2]}, 25), 1);
  }
  // Close: come to the front of the bar, then push it in.
  Vec3 front{h[0], h[1] - 0.04, h[2] - 0.015};
  if (mem.phase == 0) {
    if (norm(v.tcp - front) < 0.012) mem.phase = 1;
    return make_action(toward(v.tcp, front, 25), 1);
  }
  return make_action(toward(v.tcp, Vec3{h[0], h[1] + 0.06, front[2]}, 25), 1);
}

std::unique_ptr<Task> make_mw8_task(const std::string& name) {
  if (name == "button-press") return std::make_unique<ButtonPress>();
  if (name == "window-open") return std::make_unique<WindowOpen>();
  if (name == "drawer-open") return std::make_unique<Drawer>(true);
  if (name == "drawer-close") return std::make_unique<Drawer>(false);
  if (name == "hammer") return std::make_unique<Hammer>();
  if (name == "door-open") return std::make_unique<DoorOpen>();
  if (name == "faucet-open") return std::make_unique<Faucet>(true);
  if (name == "faucet-close") return std::make_unique<Faucet>(false);
  return nullptr;
}

}  // namespace sieve::sim
