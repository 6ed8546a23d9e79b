// The store's schema history: an ordered list of SQL migrations, the version kept in PRAGMA user_version.
#pragma once

#include <vector>

#include "feeder/store/sqlite.hpp"

namespace feeder::store {

// Migration n takes a database from user_version n-1 to n. A released migration is never edited:
// a change is a new migration at the end of the list.
struct Migration {
    int version;
    const char* description;
    const char* sql;
    bool rebuilds_table = false;  // drops and recreates a table others refer to: run with foreign keys off
};

const std::vector<Migration>& migrations();
// Makes trend_raw_minute again from trend_raw (migration 10 runs it; so does a tool that wrote trend_raw itself).
extern const char* const kTrendRawMinuteRebuild;
int latest_schema_version();

// 'FEED' in PRAGMA application_id marks a feeder store, so a stray SQLite file is refused.
constexpr int kApplicationId = 0x46454544;

// Applies every migration above the current user_version up to `target` (default: latest), each
// in one transaction that also sets user_version, and returns the version reached. Throws
// StoreError kSchema when the database is newer than `target`. Exposed so tests can build an
// old-version database.
int migrate(sql::Db& db, int target = -1);

}  // namespace feeder::store
