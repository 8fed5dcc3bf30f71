// Checkpoints: save -> load is bit-exact (weights, config, vocabulary, metadata, extra
// groups); truncated, corrupted or foreign files fail with an error naming the file.
#include "policy/checkpoint.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <sstream>

#include "common/files.h"
#include "policy/critic.h"

namespace sieve::policy {
namespace {

std::string tmp_path(const std::string& name) {
  return std::string(SIEVE_BINARY_DIR) + "/policy_ckpt_test_" + name;
}

PolicyConfig small() {
  PolicyConfig c;
  c.image_size = 16;
  c.d_model = 16;
  c.num_layers = 1;
  c.num_heads = 2;
  c.pref_embed = 8;
  c.head_hidden1 = 16;
  c.head_hidden2 = 8;
  return c;
}

TEST(Checkpoint, SaveLoadIsBitExactAndKeepsEverything) {
  Policy p(small(), 5);
  Rng rng(1);
  for (size_t i = 0; i < p.params().size(); ++i)
    p.params().data()[i] += static_cast<float>(rng.normal());
  Tokenizer tok = Tokenizer::build({"open the drawer", "press the button quickly"});
  CriticConfig cc;
  cc.z_dim = p.config().z_dim();
  cc.act_dim = p.config().act_dim();
  VectorCritic q(cc, 3);
  std::string meta = R"({"made_by":"test","success":0.93})";
  std::string path = tmp_path("ok.ckpt");
  save_checkpoint(path, p, tok, meta, {to_group("critic1", q.params())});
  Checkpoint ck = load_checkpoint(path);
  EXPECT_TRUE(ck.config == p.config());
  EXPECT_EQ(ck.tokenizer.words(), tok.words());
  EXPECT_EQ(ck.metadata, meta);
  Policy p2 = ck.make_policy();
  ASSERT_EQ(p2.params().size(), p.params().size());
  EXPECT_EQ(0,
            std::memcmp(p2.params().data(), p.params().data(), sizeof(float) * p.params().size()));
  const TensorGroup* g = ck.group("critic1");
  ASSERT_NE(g, nullptr);
  VectorCritic q2(cc, 77);
  from_group(*g, q2.params(), path);
  EXPECT_EQ(q2.params().values(), q.params().values());
  // a group of the wrong shape is refused with the names in the message
  CriticConfig other = cc;
  other.hidden = 8;
  VectorCritic q3(other, 1);
  try {
    from_group(*g, q3.params(), path);
    FAIL() << "expected a shape error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("critic.fc0.w"), std::string::npos) << e.what();
  }
  // the same forward from the loaded model, bit for bit
  PolicyBatch b;
  b.batch = 1;
  b.images_u8.assign(2 * 16 * 16 * 3, 100);
  b.tokens = {tok.encode("open the drawer")};
  b.state = {0.1f, 0.2f, 0.3f, 1.0f};
  b.pref = {0.5f, 0.5f};
  b.prune = {PruneConfig{}};
  Activations<float> a1, a2;
  EXPECT_EQ(p.forward(b, a1).mean, p2.forward(b, a2).mean);
  std::remove(path.c_str());
}

std::string saved_bytes(const std::string& path) {
  Policy p(small(), 5);
  save_checkpoint(path, p, Tokenizer::build({"a b c"}), "{}");
  return read_file(path);
}

void expect_load_error(const std::string& path, const std::string& needle) {
  try {
    load_checkpoint(path);
    FAIL() << "expected an error loading " << path;
  } catch (const std::runtime_error& e) {
    std::string msg = e.what();
    EXPECT_NE(msg.find(path), std::string::npos) << "error must name the file: " << msg;
    EXPECT_NE(msg.find(needle), std::string::npos) << msg;
  }
}

// A policy with stage II's residual branch keeps it through a checkpoint; one without it
// writes no residual keys, so its bytes are as before the branch existed.
TEST(Checkpoint, KeepsTheResidualBranch) {
  PolicyConfig c = small();
  c.residual_hidden = 6;
  c.residual_scale = 0.15;
  Policy p(c, 5);
  Tokenizer tok = Tokenizer::build({"open the drawer"});
  save_checkpoint(tmp_path("res.ckpt"), p, tok, "{}");
  Checkpoint ck = load_checkpoint(tmp_path("res.ckpt"));
  EXPECT_EQ(ck.config.residual_hidden, 6);
  EXPECT_DOUBLE_EQ(ck.config.residual_scale, 0.15);
  EXPECT_EQ(ck.make_policy().params().values(), p.params().values());
  EXPECT_FALSE(ck.config.residual_gain);
  EXPECT_FALSE(ck.config.residual_raw_w);  // absent from the file: the branch reads [z, e]
  c.residual_gain = c.residual_raw_w = true;
  Policy pw(c, 6);
  save_checkpoint(tmp_path("resw.ckpt"), pw, tok, "{}");
  Checkpoint ckw = load_checkpoint(tmp_path("resw.ckpt"));
  EXPECT_TRUE(ckw.config.residual_gain && ckw.config.residual_raw_w);
  EXPECT_EQ(ckw.make_policy().params().values(), pw.params().values());
  Policy plain(small(), 5);
  save_checkpoint(tmp_path("plain.ckpt"), plain, tok, "{}");
  EXPECT_EQ(read_file(tmp_path("plain.ckpt")).find("residual"), std::string::npos);
  EXPECT_EQ(load_checkpoint(tmp_path("plain.ckpt")).config.residual_hidden, 0);
}

// Likewise the goal head (BC's aux_goal): kept when present, no key when absent.
TEST(Checkpoint, KeepsTheGoalHead) {
  PolicyConfig c = small();
  c.goal_head = true;
  Policy p(c, 5);
  Tokenizer tok = Tokenizer::build({"open the drawer"});
  save_checkpoint(tmp_path("goal.ckpt"), p, tok, "{}");
  Checkpoint ck = load_checkpoint(tmp_path("goal.ckpt"));
  EXPECT_TRUE(ck.config.goal_head);
  EXPECT_NE(ck.make_policy().params().find("head.goal.w"), nullptr);
  EXPECT_EQ(ck.make_policy().params().values(), p.params().values());
  Policy plain(small(), 5);
  save_checkpoint(tmp_path("plain_goal.ckpt"), plain, tok, "{}");
  EXPECT_EQ(read_file(tmp_path("plain_goal.ckpt")).find("goal_head"), std::string::npos);
  EXPECT_FALSE(load_checkpoint(tmp_path("plain_goal.ckpt")).config.goal_head);
}

TEST(Checkpoint, TruncatedCorruptedAndForeignFilesGiveClearErrors) {
  std::string path = tmp_path("bad.ckpt");
  std::string bytes = saved_bytes(path);
  write_file_atomic(path, bytes.substr(0, bytes.size() / 2));
  expect_load_error(path, "checksum");
  write_file_atomic(path, bytes.substr(0, 10));
  expect_load_error(path, "truncated");
  std::string flipped = bytes;
  flipped[flipped.size() / 3] ^= 0x5a;
  write_file_atomic(path, flipped);
  expect_load_error(path, "checksum");
  std::string foreign = bytes;
  foreign[0] = 'X';
  write_file_atomic(path, foreign);
  expect_load_error(path, "magic");
  expect_load_error(tmp_path("missing.ckpt"), "missing.ckpt");
  std::remove(path.c_str());
}

TEST(Checkpoint, WritesAtomicallyOverAnExistingFile) {
  std::string path = tmp_path("atomic.ckpt");
  saved_bytes(path);
  Policy p(small(), 6);
  save_checkpoint(path, p, Tokenizer(), "second");
  EXPECT_EQ(load_checkpoint(path).metadata, "second");
  // no temporary file is left beside it
  std::ifstream tmp(path + ".tmp");
  EXPECT_FALSE(tmp.good());
  std::remove(path.c_str());
}

}  // namespace
}  // namespace sieve::policy
