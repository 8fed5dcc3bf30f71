// One task's episode: reset, step, observe, score, perturb. See env.h.
#include "sim/env.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "common/paths.h"

namespace sieve::sim {

namespace {
// Workspace of the tool centre point (metres).
constexpr double kTcpLo[3] = {-0.35, 0.30, 0.015};
constexpr double kTcpHi[3] = {0.35, 0.95, 0.35};
constexpr double kFingerTravel = 0.03;
constexpr int kSettleSteps = 40;  // physics steps after reset so resting objects settle

uint64_t fnv1a(const std::string& s, uint64_t h = 1469598103934665603ull) {
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

// A stream of its own for each purpose, so that e.g. a visual perturbation never changes
// the layout drawn for the same seed.
Rng stream(uint64_t seed, const std::string& scene, const char* purpose) {
  std::seed_seq seq{static_cast<uint32_t>(seed), static_cast<uint32_t>(seed >> 32),
                    static_cast<uint32_t>(fnv1a(scene)), static_cast<uint32_t>(fnv1a(purpose))};
  return Rng(seq);
}

double clampd(double v, double lo, double hi) { return std::min(hi, std::max(lo, v)); }

void set_material(mjModel* m, const char* geom, const std::string& material) {
  int g = mj_name2id(m, mjOBJ_GEOM, geom);
  int mat = mj_name2id(m, mjOBJ_MATERIAL, material.c_str());
  if (g >= 0 && mat >= 0) m->geom_matid[g] = mat;
}

// Rotates the named world-fixed camera about `pivot`: yaw about +z, pitch about the camera's
// horizontal axis, and scales its distance to the pivot.
void move_camera(mjModel* m, int cam, const double pivot[3], double yaw, double pitch,
                 double scale) {
  double* pos = m->cam_pos + 3 * cam;
  double* quat = m->cam_quat + 4 * cam;
  double qyaw[4], qpitch[4], q[4], tmp[4];
  double zaxis[3] = {0, 0, 1};
  double xcam[3] = {1, 0, 0}, xworld[3];
  mju_rotVecQuat(xworld, xcam, quat);
  mju_axisAngle2Quat(qyaw, zaxis, yaw);
  mju_axisAngle2Quat(qpitch, xworld, pitch);
  mju_mulQuat(q, qyaw, qpitch);
  double rel[3] = {pos[0] - pivot[0], pos[1] - pivot[1], pos[2] - pivot[2]}, rr[3];
  mju_rotVecQuat(rr, rel, q);
  for (int i = 0; i < 3; ++i) pos[i] = pivot[i] + scale * rr[i];
  mju_mulQuat(tmp, q, quat);
  mju_normalize4(tmp);
  for (int i = 0; i < 4; ++i) quat[i] = tmp[i];
}

double sign(Rng& rng) { return (rng() & 1) ? 1.0 : -1.0; }
}  // namespace

double gripper_opening(const mjModel* m, const mjData* d) {
  int jl = mj_name2id(m, mjOBJ_JOINT, "finger_l"), jr = mj_name2id(m, mjOBJ_JOINT, "finger_r");
  double ql = d->qpos[m->jnt_qposadr[jl]], qr = d->qpos[m->jnt_qposadr[jr]];
  return clampd(1.0 - (ql + qr) / (2 * kFingerTravel), 0.0, 1.0);
}

Env::Env(const std::string& task, EnvConfig cfg) : task_(make_task(task)), cfg_(std::move(cfg)) {
  if (cfg_.image_size < 8 || cfg_.image_size > 512)
    throw std::invalid_argument("image size must be 8..512, got " + std::to_string(cfg_.image_size));
  model_ = load_model(sieve_path("sim/scenes/" + task_->scene()));
  pristine_.reset(mj_copyModel(nullptr, model_.get()));
  data_.reset(mj_makeData(model_.get()));
  task_->bind(model_.get());
  const mjModel* m = model_.get();
  cam_front_ = require_id(m, mjOBJ_CAMERA, "front");
  cam_wrist_ = require_id(m, mjOBJ_CAMERA, "wrist");
  mocap_body_ = m->body_mocapid[require_id(m, mjOBJ_BODY, "mocap")];
  tcp_site_ = require_id(m, mjOBJ_SITE, "tcp");
  finger_l_qpos_ = m->jnt_qposadr[require_id(m, mjOBJ_JOINT, "finger_l")];
  finger_r_qpos_ = m->jnt_qposadr[require_id(m, mjOBJ_JOINT, "finger_r")];
  int hj = require_id(m, mjOBJ_JOINT, "hand_free");
  hand_qpos_ = m->jnt_qposadr[hj];
  hand_qvel_ = m->jnt_dofadr[hj];
  mj_forward(model_.get(), data_.get());
  int hand = require_id(m, mjOBJ_BODY, "hand");
  tcp_offset_ = site_pos(data_.get(), tcp_site_) - body_pos(data_.get(), hand);
  if (cfg_.render) renderer_ = std::make_unique<Renderer>(model_.get());
  instruction_ = task_->instructions().at(0);
}

Env::~Env() = default;

Vec3 Env::tcp() const { return site_pos(data_.get(), tcp_site_); }

const Observation& Env::reset(uint64_t seed, int instruction) {
  mjModel* m = model_.get();
  mjData* d = data_.get();
  mj_copyModel(m, pristine_.get());
  mj_resetData(m, d);
  const std::string scene = task_->scene();
  Rng layout = stream(seed, scene, "layout");
  const int layout_sev = cfg_.perturb.severity(PerturbKind::kLayout);
  task_->reset(m, d, layout, 0.012 * layout_sev);

  // Distractors: parked below the floor unless a layout or distractor perturbation places
  // them. Alone, the distractor kind places layout's objects at the same spots but without
  // collisions, so that it changes pixels and never physics.
  const int distractor_sev = cfg_.perturb.severity(PerturbKind::kDistractor);
  if (int s = std::max(layout_sev, distractor_sev)) {
    Rng dr = stream(seed, scene, "distractors");
    const int n = std::min(4, (s * 4 + 4) / 5);
    const double half_h[4] = {0.03, 0.04, 0.03, 0.02};
    for (int i = 0; i < n; ++i) {
      int b = require_id(m, mjOBJ_BODY, "distractor" + std::to_string(i));
      double side = (i % 2 == 0) ? -1.0 : 1.0;
      m->body_pos[3 * b + 0] = side * uniform(dr, 0.27, 0.42);
      m->body_pos[3 * b + 1] = uniform(dr, 0.40, 0.92);
      m->body_pos[3 * b + 2] = half_h[i];
      if (layout_sev == 0)
        for (int g = m->body_geomadr[b]; g < m->body_geomadr[b] + m->body_geomnum[b]; ++g)
          m->geom_contype[g] = m->geom_conaffinity[g] = 0;
    }
  }

  // Gripper at its initial pose, fingers open.
  Vec3 hand = task_->hand_init() - tcp_offset_;
  for (int i = 0; i < 3; ++i) {
    d->mocap_pos[3 * mocap_body_ + i] = hand[i];
    d->qpos[hand_qpos_ + i] = hand[i];
  }
  d->mocap_quat[4 * mocap_body_ + 0] = 1;
  for (int i = 1; i < 4; ++i) d->mocap_quat[4 * mocap_body_ + i] = 0;
  d->qpos[hand_qpos_ + 3] = 1;
  for (int i = 4; i < 7; ++i) d->qpos[hand_qpos_ + i] = 0;
  d->qpos[finger_l_qpos_] = d->qpos[finger_r_qpos_] = 0;
  for (int i = 0; i < m->nu; ++i) d->ctrl[i] = 0;

  Rng visual = stream(seed, scene, "visual");
  apply_visual_randomization(visual);

  auto ins = task_->instructions();
  if (instruction >= static_cast<int>(ins.size()))
    throw std::invalid_argument("instruction index " + std::to_string(instruction) + " >= " +
                                std::to_string(ins.size()));
  if (instruction < 0) {
    instruction = 0;
    if (cfg_.train_randomize) {
      Rng ir = stream(seed, task_->name(), "instruction");
      instruction = static_cast<int>(ir() % ins.size());
    }
  }
  instruction_ = ins[instruction];

  mj_forward(m, d);
  for (int i = 0; i < kSettleSteps; ++i) mj_step(m, d);
  d->time = 0;

  t_ = 0;
  done_ = succeeded_ = false;
  a1_ = a2_ = Action{0, 0, 0, 0};
  expert_mem_ = ExpertMemory{};
  reach_d0_ = std::max(0.05, norm(tcp() - task_->reach_point(m, d)));
  phi_prev_ = potential();
  observe();
  return obs_;
}

void Env::apply_visual_randomization(Rng& rng) {
  mjModel* m = model_.get();
  int key = mj_name2id(m, mjOBJ_LIGHT, "key"), fill = mj_name2id(m, mjOBJ_LIGHT, "fill");
  const double pivot[3] = {0.0, 0.62, 0.0};
  const double deg = M_PI / 180.0;
  if (cfg_.train_randomize) {
    // Training randomisation: the training materials, mild light and camera jitter.
    set_material(m, "table", "table_train" + std::to_string(rng() % 3));
    std::string floor = "floor_train" + std::to_string(rng() % 2);
    set_material(m, "floor", floor);
    set_material(m, "wall", floor);
    double f = uniform(rng, 0.85, 1.15);
    for (int l : {key, fill})
      for (int c = 0; c < 3; ++c) m->light_diffuse[3 * l + c] *= f;
    for (int c = 0; c < 2; ++c) m->light_dir[3 * key + c] += uniform(rng, -0.08, 0.08);
    move_camera(m, cam_front_, pivot, uniform(rng, -1, 1) * deg, uniform(rng, -1, 1) * deg,
                uniform(rng, 0.985, 1.015));
  }
  if (int s = cfg_.perturb.severity(PerturbKind::kLight)) {
    bool dim = rng() & 1;
    double f = dim ? 1.0 - 0.15 * s : 1.0 + 0.25 * s;
    double tint = 0.08 * s;
    double col[3];
    for (double& c : col) c = 1.0 + tint * uniform(rng, -1.0, 1.0);
    for (int l : {key, fill})
      for (int c = 0; c < 3; ++c)
        m->light_diffuse[3 * l + c] = clampd(m->light_diffuse[3 * l + c] * f * col[c], 0, 1);
    for (int c = 0; c < 3; ++c) {
      m->vis.headlight.diffuse[c] = static_cast<float>(clampd(m->vis.headlight.diffuse[c] * f, 0, 1));
      m->vis.headlight.ambient[c] = static_cast<float>(clampd(m->vis.headlight.ambient[c] * f, 0, 1));
    }
    // Turn the key light's direction about the vertical by 15 degrees per level.
    double a = sign(rng) * 15.0 * s * deg;
    double* dir = m->light_dir + 3 * key;
    double x = dir[0], y = dir[1];
    dir[0] = std::cos(a) * x - std::sin(a) * y;
    dir[1] = std::sin(a) * x + std::cos(a) * y;
    dir[2] *= 1.0 - 0.08 * s;
  }
  if (int s = cfg_.perturb.severity(PerturbKind::kBackground)) {
    // Severity decides how many surfaces change: 1 wall; 2 wall+floor; 3 table;
    // 4 table+floor+wall; 5 all of them and a colour cast on the table.
    std::string table = "table_eval" + std::to_string(rng() % 6);
    std::string floor = "floor_eval" + std::to_string(rng() % 5);
    std::string wall = "floor_eval" + std::to_string(rng() % 5);
    if (s == 1 || s == 2 || s >= 4) set_material(m, "wall", wall);
    if (s == 2 || s >= 4) set_material(m, "floor", floor);
    if (s >= 3) set_material(m, "table", table);
    if (s == 5) {
      int g = mj_name2id(m, mjOBJ_GEOM, "table");
      int mat = m->geom_matid[g];
      for (int c = 0; c < 3; ++c) m->mat_rgba[4 * mat + c] = static_cast<float>(uniform(rng, 0.5, 1.0));
    }
  }
  if (int s = cfg_.perturb.severity(PerturbKind::kCamera)) {
    move_camera(m, cam_front_, pivot, sign(rng) * 3.0 * s * deg, sign(rng) * 2.0 * s * deg,
                1.0 + sign(rng) * 0.04 * s);
  }
}

double Env::potential() const {
  double p = task_->progress(model_.get(), data_.get());
  double reach = clampd(1.0 - norm(tcp() - task_->reach_point(model_.get(), data_.get())) / reach_d0_, 0, 1);
  return 0.25 * reach + 0.75 * p;
}

StepResult Env::step(const Action& a_in) {
  if (done_) throw std::logic_error("episode is over; call reset() first");
  for (float v : a_in)
    if (!std::isfinite(v)) throw std::invalid_argument("action has a non-finite component");
  Action a;
  for (int i = 0; i < 4; ++i) a[i] = std::min(1.0f, std::max(-1.0f, a_in[i]));
  mjModel* m = model_.get();
  mjData* d = data_.get();
  for (int i = 0; i < 3; ++i) {
    double* mp = d->mocap_pos + 3 * mocap_body_ + i;
    double target_tcp = *mp + tcp_offset_[i] + kActionScale * a[i];
    *mp = clampd(target_tcp, kTcpLo[i], kTcpHi[i]) - tcp_offset_[i];
  }
  double finger = 0.5 * kFingerTravel * (a[3] + 1.0);
  for (int i = 0; i < m->nu; ++i) d->ctrl[i] = finger;
  for (int i = 0; i < kFrameSkip; ++i) mj_step(m, d);
  ++t_;

  StepResult r;
  r.success = task_->success(m, d);
  r.progress = r.success ? 1.0 : task_->progress(m, d);
  double phi = r.success ? 1.0 : potential();
  bool first_success = r.success && !succeeded_;
  // Efficiency: progress made, a bonus at success, a per-step time penalty.
  r.vec_reward[0] = 10.0 * (phi - phi_prev_) + (first_success ? 10.0 : 0.0) - 0.1;
  // Safety: minus action energy, minus jerk (second difference of the commanded motion).
  double energy = 0, jerk = 0;
  for (int i = 0; i < 3; ++i) {
    energy += a[i] * a[i];
    double j = a[i] - 2.0 * a1_[i] + a2_[i];
    jerk += j * j;
  }
  r.vec_reward[1] = -(0.1 * energy + 0.05 * jerk);
  r.reward = 10.0 * phi;
  phi_prev_ = phi;
  a2_ = a1_;
  a1_ = a;
  succeeded_ = succeeded_ || r.success;
  done_ = r.success || t_ >= task_->horizon();
  r.done = done_;
  observe();
  return r;
}

Action Env::expert_action(const ExpertParams& p) {
  ExpertView v{model_.get(), data_.get(), tcp(), gripper_opening(model_.get(), data_.get())};
  Action raw = task_->expert(v, expert_mem_);
  Action out = raw;
  double mx = 0;
  for (int i = 0; i < 3; ++i) {
    out[i] = std::min(1.0f, std::max(-1.0f, raw[i]));
    mx = std::max(mx, std::fabs(static_cast<double>(out[i])));
  }
  double speed = clampd(p.speed, 0.05, 1.0);
  if (mx > speed)
    for (int i = 0; i < 3; ++i) out[i] = static_cast<float>(out[i] * speed / mx);
  double s = clampd(p.smoothness, 0.0, 0.95);
  for (int i = 0; i < 3; ++i)
    out[i] = static_cast<float>(s * expert_mem_.prev[i] + (1.0 - s) * out[i]);
  out[3] = std::min(1.0f, std::max(-1.0f, raw[3]));
  expert_mem_.prev = out;
  return out;
}

void Env::observe() {
  const mjModel* m = model_.get();
  Vec3 p = tcp();
  obs_.state = {static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2]),
                static_cast<float>(gripper_opening(m, data_.get()))};
  obs_.size = cfg_.image_size;
  obs_.images = false;
  if (cfg_.render && !cfg_.lazy_images) render_images();
}

void Env::render_images() {
  const size_t n = static_cast<size_t>(cfg_.image_size) * cfg_.image_size * 3;
  obs_.front.resize(n);
  obs_.wrist.resize(n);
  const int cams[2] = {cam_front_, cam_wrist_};
  uint8_t* const out[2] = {obs_.front.data(), obs_.wrist.data()};
  renderer_->render(model_.get(), data_.get(), cams, out, 2, cfg_.image_size);
  obs_.images = true;
  ++frames_rendered_;
}

const Observation& Env::observe_images() {
  if (cfg_.render && !obs_.images) render_images();
  return obs_;
}

std::vector<uint8_t> Env::render_camera(const std::string& camera, int size) {
  int cam = camera == "front" ? cam_front_ : camera == "wrist" ? cam_wrist_ : -1;
  if (cam < 0) throw std::invalid_argument("unknown camera '" + camera + "'; valid: front, wrist");
  if (!renderer_) renderer_ = std::make_unique<Renderer>(model_.get());
  std::vector<uint8_t> rgb(static_cast<size_t>(size) * size * 3);
  renderer_->render(model_.get(), data_.get(), cam, size, rgb.data());
  return rgb;
}

std::vector<double> Env::physics_state() const {
  const mjModel* m = model_.get();
  const mjData* d = data_.get();
  std::vector<double> s{d->time};
  s.insert(s.end(), d->qpos, d->qpos + m->nq);
  s.insert(s.end(), d->qvel, d->qvel + m->nv);
  s.insert(s.end(), d->act, d->act + m->na);
  s.insert(s.end(), d->mocap_pos, d->mocap_pos + 3 * m->nmocap);
  s.insert(s.end(), d->mocap_quat, d->mocap_quat + 4 * m->nmocap);
  return s;
}

}  // namespace sieve::sim
