// The jobs table's columns as both job stores (job_store.cc, job_store_pg.cc) write and read
// them: one list, from which each store's INSERT, its SELECT and the reading of a row into a
// JobRecord all follow, so that the column order and a JobRecord's fields cannot drift apart.
// (The tables themselves are each store's schema: the column types differ.)
#pragma once
#include <string>
#include <type_traits>

#include "server/job_store.h"

namespace sieve::server::job_columns {

// Calls f(column, field) for each column a job's row stores, in column order; J is JobRecord
// or const JobRecord. The fields are std::string or int64_t.
template <class J, class F>
void for_each(J& j, F&& f) {
  f("id", j.id);
  f("name", j.name);
  f("status", j.status);
  f("created", j.created);
  f("started", j.started);
  f("finished", j.finished);
  f("error", j.error);
  f("grid", j.grid_json);
  f("total", j.total);
  f("pinned", j.pinned);
}

// "INSERT INTO jobs (id, .., pinned) VALUES (p(1), .., p(n))": p(i) is the store's
// placeholder of the i-th value ("?" in SQLite, "$i" in PostgreSQL).
template <class Placeholder>
std::string insert_sql(Placeholder p) {
  std::string cols, values;
  int i = 0;
  const JobRecord none;
  for_each(none, [&](const char* column, const auto&) {
    const std::string sep = i++ ? ", " : "";
    cols += sep + column;
    values += sep + std::string(p(i));
  });
  return "INSERT INTO jobs (" + cols + ") VALUES (" + values + ")";
}

// "SELECT j.id, .., j.pinned, (stored episodes) FROM jobs j": the columns in for_each's order,
// then the count of the job's stored episodes (JobRecord::done). Callers append WHERE / ORDER BY.
inline const std::string& select_sql() {
  static const std::string sql = [] {
    std::string s = "SELECT ";
    const JobRecord none;
    for_each(none, [&](const char* column, const auto&) { s += "j." + std::string(column) + ", "; });
    return s + "(SELECT COUNT(*) FROM episodes e WHERE e.job = j.id) FROM jobs j";
  }();
  return sql;
}

// A JobRecord from a row of select_sql(): text(c) and integer(c) read column c.
template <class Text, class Integer>
JobRecord read_row(Text text, Integer integer) {
  JobRecord j;
  int c = 0;
  for_each(j, [&](const char*, auto& field) {
    if constexpr (std::is_same_v<std::decay_t<decltype(field)>, std::string>)
      field = text(c++);
    else
      field = integer(c++);
  });
  j.done = integer(c);
  return j;
}

}  // namespace sieve::server::job_columns
