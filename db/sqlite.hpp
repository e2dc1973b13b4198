#pragma once
// Thin RAII wrappers over sqlite3 (one connection per thread; SQLite serializes writers, WAL
// lets readers run beside the writer). Errors throw db::DbError with SQLite's message and code.

#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>

struct sqlite3;
struct sqlite3_stmt;

namespace hydroarm::db {

class DbError : public std::runtime_error {
 public:
  DbError(const std::string& what, int code) : std::runtime_error(what), code_(code) {}
  int code() const { return code_; }  // SQLite result code (e.g. SQLITE_FULL = 13, SQLITE_BUSY = 5)
  bool disk_full() const { return (code_ & 0xff) == 13; }

 private:
  int code_;
};

class Statement;

class Database {
 public:
  // Opens (creating) the file; WAL journal, foreign keys on, a busy timeout.
  explicit Database(const std::string& path);
  ~Database();
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  void exec(const std::string& sql);
  Statement prepare(const std::string& sql);
  int user_version();
  void set_user_version(int v);
  std::int64_t last_insert_id() const;
  int changes() const;
  // False also after SQLite rolled a transaction back by itself (on SQLITE_FULL, IOERR, NOMEM,
  // BUSY it may): its savepoints are gone then too.
  bool in_transaction() const;
  sqlite3* handle() { return db_; }

 private:
  sqlite3* db_ = nullptr;
};

class Statement {
 public:
  Statement(Database& db, const std::string& sql);
  ~Statement();
  Statement(Statement&& o) noexcept : db_(o.db_), st_(o.st_) { o.st_ = nullptr; }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& bind(int i, double v);
  Statement& bind(int i, std::int64_t v);
  Statement& bind(int i, int v) { return bind(i, static_cast<std::int64_t>(v)); }
  Statement& bind(int i, const std::string& v);
  Statement& bind_blob(int i, std::span<const double> v);
  // Not copied: `v` must stay valid and unchanged until the statement is stepped and reset.
  Statement& bind_blob_static(int i, std::span<const double> v);
  Statement& bind_null(int i);
  bool step();  // true: a row is available
  void reset();
  double column_double(int i);
  std::int64_t column_int(int i);
  std::string column_text(int i);
  std::optional<std::string> column_text_or_null(int i);
  std::span<const double> column_blob_doubles(int i);

 private:
  Database* db_;
  sqlite3_stmt* st_ = nullptr;
};

// BEGIN IMMEDIATE ... COMMIT, rolled back if not committed.
class Transaction {
 public:
  explicit Transaction(Database& db);
  ~Transaction();
  void commit();

 private:
  Database& db_;
  bool done_ = false;
};

}  // namespace hydroarm::db
