// Shared fixtures of the server's unit tests: a small untrained model behind a started engine.
#pragma once
#include <memory>

#include "server/engine.h"

namespace sieve::server {

// A one-layer, 32-wide untrained policy that knows three instructions, served by a started
// engine with options o.
inline std::shared_ptr<Engine> small_engine(EngineOptions o = {}) {
  policy::PolicyConfig c;
  c.num_layers = 1;
  c.d_model = 32;
  c.num_heads = 2;
  c.pref_embed = 16;
  c.head_hidden1 = 32;
  c.head_hidden2 = 16;
  auto e = std::make_shared<Engine>(random_model(c, 3, {"open the drawer", "press the button", "close the window"}), o);
  e->start();
  return e;
}

}  // namespace sieve::server
