// Pool job kinds over checksummed containers; see pool_kind.h.
#include "common/pool_kind.h"

#include <utility>

namespace sieve {

PoolJobKind::PoolJobKind(const char* name, const char* request_magic, const char* reply_magic, uint32_t version,
                         Serve serve)
    : name_(name),
      request_magic_(request_magic),
      reply_magic_(reply_magic),
      version_(version),
      kind_(name, [what = "a job of kind " + name_, request_magic, reply_magic, version,
                   serve = std::move(serve)](const std::string& request) {
        BinaryReader r(request, request_magic, version, what);
        BinaryWriter w(reply_magic, version);
        serve(r, w);
        if (!r.at_end()) r.fail("trailing bytes");
        return w.finish();
      }) {}

PoolJob PoolJobKind::job(const std::function<void(BinaryWriter&)>& put, std::string name) const {
  BinaryWriter w(request_magic_, version_);
  put(w);
  return {name_, w.finish(), std::move(name)};
}

void PoolJobKind::run(WorkerPool& pool, const std::vector<PoolJob>& jobs,
                      const std::function<void(size_t, BinaryReader&)>& read,
                      const std::function<bool()>& should_stop) const {
  pool.run(
      jobs,
      [&](size_t i, std::string& reply) {
        BinaryReader r(std::move(reply), reply_magic_, version_, jobs[i].name + "'s reply");
        read(i, r);
        if (!r.at_end()) r.fail("trailing bytes");
      },
      should_stop);
}

}  // namespace sieve
