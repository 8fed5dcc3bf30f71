// libFuzzer target over everything that reads untrusted request bytes: base64, PNG/JPEG
// header sniffing and decoding, the JSON / multipart / OpenVLA act parsers, validation
// against a model (make_input), and the language-to-preference parser.
// Build: CC=clang CXX=clang++ cmake -DSIEVE_FUZZ=ON -DSIEVE_SANITIZE=ON
//        -DCMAKE_CXX_FLAGS=-fsanitize=fuzzer-no-link; run: sieve_fuzz_request -max_total_time=600
// The first byte picks the entry point; ApiError / ParseError are the expected outcomes.
#include <cstdint>
#include <string>

#include "lang/preference_parser.h"
#include "server/act.h"
#include "server/api_error.h"
#include "server/engine.h"
#include "server/image_codec.h"

using namespace sieve::server;

namespace {
Engine& engine() {
  static Engine* e = [] {
    sieve::policy::PolicyConfig c;
    c.num_layers = 1;
    c.d_model = 16;
    c.num_heads = 2;
    c.pref_embed = 8;
    c.head_hidden1 = 16;
    c.head_hidden2 = 8;
    return new Engine(random_model(c, 1, {"open the drawer", "press the button"}), EngineOptions{});
  }();
  return *e;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::string in(reinterpret_cast<const char*>(data + 1), size - 1);
  Limits lim;
  lim.max_image_side = 256;
  static const sieve::lang::PreferenceParser parser({"drawer", "button"});
  try {
    switch (data[0] % 6) {
      case 0: {
        ActRequest r = parse_act_json(in, lim);
        Resolved res;
        make_input(r, engine(), parser, 0.5, &res);
        break;
      }
      case 1: {
        bool d, c;
        ActRequest r = parse_act_openvla(in, lim, &d, &c);
        Resolved res;
        make_input(r, engine(), parser, 0.5, &res);
        break;
      }
      case 2: decode_image(in, lim.max_image_side, "f"); break;
      case 3: decode_image(base64_decode(in, "f"), lim.max_image_side, "f"); break;
      case 4: parser.parse(in); break;
      case 5: {
        // Multipart text fields: split the input at '\n' into name=value parts.
        std::vector<FormPart> parts;
        size_t i = 0;
        while (i < in.size() && parts.size() < 16) {
          size_t j = in.find('\n', i);
          if (j == std::string::npos) j = in.size();
          std::string line = in.substr(i, j - i);
          size_t eq = line.find('=');
          parts.push_back({line.substr(0, eq), "", "", eq == std::string::npos ? "" : line.substr(eq + 1)});
          i = j + 1;
        }
        parse_act_multipart(parts, lim);
        break;
      }
    }
  } catch (const ApiError&) {
  } catch (const sieve::lang::ParseError&) {
  }
  return 0;
}
