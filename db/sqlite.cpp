#include "db/sqlite.hpp"

#include <sqlite3.h>

namespace hydroarm::db {

namespace {
[[noreturn]] void fail(sqlite3* db, int rc, const std::string& what) {
  throw DbError(what + ": " + (db ? sqlite3_errmsg(db) : sqlite3_errstr(rc)), db ? sqlite3_extended_errcode(db) : rc);
}
}  // namespace

Database::Database(const std::string& path) {
  const int rc = sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX,
                                 nullptr);
  if (rc != SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : sqlite3_errstr(rc);
    sqlite3_close(db_);
    db_ = nullptr;
    throw DbError(path + ": cannot open database: " + msg, rc);
  }
  sqlite3_extended_result_codes(db_, 1);
  sqlite3_busy_timeout(db_, 5000);
  // A new file's page size (before the WAL switch writes its header; an existing store keeps its
  // own): a sample row is ~390 bytes, and 16 KiB pages took ~2x the rows/s of 4 KiB ones with
  // fewer bytes per row (db/README.md).
  exec("PRAGMA page_size = 16384");
  exec("PRAGMA journal_mode = WAL");
  exec("PRAGMA synchronous = NORMAL");  // WAL + NORMAL: committed data survives a process crash
  exec("PRAGMA foreign_keys = ON");
}

Database::~Database() { sqlite3_close_v2(db_); }

void Database::exec(const std::string& sql) {
  char* err = nullptr;
  const int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err);
  if (rc != SQLITE_OK) {
    const std::string msg = err ? err : sqlite3_errstr(rc);
    sqlite3_free(err);
    throw DbError("sqlite: " + msg, sqlite3_extended_errcode(db_));
  }
}

Statement Database::prepare(const std::string& sql) { return Statement(*this, sql); }

int Database::user_version() {
  Statement s(*this, "PRAGMA user_version");
  s.step();
  return static_cast<int>(s.column_int(0));
}

void Database::set_user_version(int v) { exec("PRAGMA user_version = " + std::to_string(v)); }
std::int64_t Database::last_insert_id() const { return sqlite3_last_insert_rowid(db_); }
int Database::changes() const { return sqlite3_changes(db_); }
bool Database::in_transaction() const { return sqlite3_get_autocommit(db_) == 0; }

Statement::Statement(Database& db, const std::string& sql) : db_(&db) {
  const int rc = sqlite3_prepare_v2(db.handle(), sql.c_str(), -1, &st_, nullptr);
  if (rc != SQLITE_OK) fail(db.handle(), rc, "sqlite: prepare \"" + sql.substr(0, 60) + "\"");
}

Statement::~Statement() { sqlite3_finalize(st_); }

Statement& Statement::bind(int i, double v) {
  if (sqlite3_bind_double(st_, i, v) != SQLITE_OK) fail(db_->handle(), 0, "sqlite: bind");
  return *this;
}
Statement& Statement::bind(int i, std::int64_t v) {
  if (sqlite3_bind_int64(st_, i, v) != SQLITE_OK) fail(db_->handle(), 0, "sqlite: bind");
  return *this;
}
Statement& Statement::bind(int i, const std::string& v) {
  if (sqlite3_bind_text(st_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT) != SQLITE_OK)
    fail(db_->handle(), 0, "sqlite: bind");
  return *this;
}
Statement& Statement::bind_blob(int i, std::span<const double> v) {
  if (sqlite3_bind_blob(st_, i, v.data(), static_cast<int>(v.size_bytes()), SQLITE_TRANSIENT) != SQLITE_OK)
    fail(db_->handle(), 0, "sqlite: bind");
  return *this;
}
Statement& Statement::bind_blob_static(int i, std::span<const double> v) {
  if (sqlite3_bind_blob(st_, i, v.data(), static_cast<int>(v.size_bytes()), SQLITE_STATIC) != SQLITE_OK)
    fail(db_->handle(), 0, "sqlite: bind");
  return *this;
}
Statement& Statement::bind_null(int i) {
  if (sqlite3_bind_null(st_, i) != SQLITE_OK) fail(db_->handle(), 0, "sqlite: bind");
  return *this;
}

bool Statement::step() {
  const int rc = sqlite3_step(st_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  fail(db_->handle(), rc, "sqlite: step");
}

void Statement::reset() {
  sqlite3_reset(st_);
  sqlite3_clear_bindings(st_);
}

double Statement::column_double(int i) { return sqlite3_column_double(st_, i); }
std::int64_t Statement::column_int(int i) { return sqlite3_column_int64(st_, i); }
std::string Statement::column_text(int i) {
  const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(st_, i));
  return p ? std::string(p, static_cast<std::size_t>(sqlite3_column_bytes(st_, i))) : std::string();
}
std::optional<std::string> Statement::column_text_or_null(int i) {
  if (sqlite3_column_type(st_, i) == SQLITE_NULL) return std::nullopt;
  return column_text(i);
}
std::span<const double> Statement::column_blob_doubles(int i) {
  const void* p = sqlite3_column_blob(st_, i);
  const int n = sqlite3_column_bytes(st_, i);
  return {static_cast<const double*>(p), static_cast<std::size_t>(n) / sizeof(double)};
}

Transaction::Transaction(Database& db) : db_(db) { db_.exec("BEGIN IMMEDIATE"); }
Transaction::~Transaction() {
  if (!done_) {
    try {
      db_.exec("ROLLBACK");
    } catch (...) {
    }
  }
}
void Transaction::commit() {
  db_.exec("COMMIT");
  done_ = true;
}

}  // namespace hydroarm::db
