// Schema migrations of the history store, applied in order, one transaction each.
#include "feeder/store/migrations.hpp"

#include <string>

namespace feeder::store {

namespace {

// v1: doses, meal runs, events, audit, users, kv.
// Times are INTEGER ms since the Unix epoch (UTC); days are TEXT 'YYYY-MM-DD' (farm-local).
const char* const kV1 = R"sql(
CREATE TABLE meal_runs (
  id           INTEGER PRIMARY KEY AUTOINCREMENT,
  pond         TEXT NOT NULL CHECK (pond <> ''),
  meal         TEXT NOT NULL CHECK (meal <> ''),
  local_date   TEXT NOT NULL CHECK (local_date GLOB '[0-9][0-9][0-9][0-9]-[0-9][0-9]-[0-9][0-9]'),
  local_time   TEXT NOT NULL DEFAULT '',
  scheduled_at INTEGER NOT NULL,
  planned_g    REAL NOT NULL CHECK (planned_g >= 0),
  plan_json    TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(plan_json)),
  status       TEXT NOT NULL DEFAULT 'pending'
               CHECK (status IN ('pending','running','done','held','skipped','missed')),
  reason       TEXT NOT NULL DEFAULT '',
  created_at   INTEGER NOT NULL,
  updated_at   INTEGER NOT NULL,
  started_at   INTEGER,
  finished_at  INTEGER,
  UNIQUE (pond, meal, local_date)
);
CREATE INDEX meal_runs_date ON meal_runs (local_date, pond);

-- AUTOINCREMENT: ids come from sqlite_sequence and are never handed out twice, even after the
-- newest rows were deleted (a plain rowid would reuse max(id)+1). The id goes to a dispenser,
-- which refuses an id it has seen; it must fit the register's uint32 (0 means "no dose").
CREATE TABLE doses (
  id           INTEGER PRIMARY KEY AUTOINCREMENT CHECK (id BETWEEN 1 AND 4294967295),
  pond         TEXT NOT NULL CHECK (pond <> ''),
  zone         TEXT NOT NULL,
  dispenser    TEXT NOT NULL CHECK (dispenser <> ''),
  bus          TEXT NOT NULL,
  unit_id      INTEGER NOT NULL CHECK (unit_id BETWEEN 1 AND 247),
  meal_run     INTEGER REFERENCES meal_runs (id),
  target_g     REAL NOT NULL CHECK (target_g > 0),
  delivered_g  REAL,
  error_g      REAL,
  controller   TEXT NOT NULL,
  status       TEXT NOT NULL DEFAULT 'pending'
               CHECK (status IN ('pending','sent','running','delivered','aborted','failed','lost')),
  fault        TEXT NOT NULL DEFAULT '',
  requested_by TEXT NOT NULL,
  request_id   TEXT UNIQUE,  -- NULLs are distinct in SQLite: unique only when given
  created_at   INTEGER NOT NULL,
  sent_at      INTEGER,
  started_at   INTEGER,
  finished_at  INTEGER,
  local_day    TEXT NOT NULL CHECK (local_day GLOB '[0-9][0-9][0-9][0-9]-[0-9][0-9]-[0-9][0-9]'),
  -- a row is consistent or it is not written at all
  CHECK ((status IN ('delivered','aborted','failed','lost')) = (finished_at IS NOT NULL)),
  CHECK (status <> 'sent' OR sent_at IS NOT NULL),
  CHECK (status <> 'running' OR started_at IS NOT NULL),
  CHECK ((delivered_g IS NULL) = (error_g IS NULL))
);
CREATE INDEX doses_unfinished ON doses (id) WHERE status IN ('pending','sent','running');
CREATE INDEX doses_meal ON doses (meal_run) WHERE meal_run IS NOT NULL;
CREATE INDEX doses_day ON doses (local_day, pond);
CREATE INDEX doses_dispenser ON doses (dispenser, id);

CREATE TABLE events (
  id         INTEGER PRIMARY KEY AUTOINCREMENT,
  at         INTEGER NOT NULL,
  severity   TEXT NOT NULL CHECK (severity IN ('info','warning','alarm')),
  kind       TEXT NOT NULL CHECK (kind <> ''),
  pond       TEXT,
  dispenser  TEXT,
  dose       INTEGER,  -- no foreign key: the bus may report a dose this store never made
  text       TEXT NOT NULL DEFAULT '',
  active     INTEGER NOT NULL DEFAULT 0 CHECK (active IN (0, 1)),
  acked_by   TEXT,
  acked_at   INTEGER,
  cleared_at INTEGER,
  CHECK ((acked_by IS NULL) = (acked_at IS NULL))
);
CREATE INDEX events_active ON events (id) WHERE active = 1;

CREATE TABLE audit (
  id        INTEGER PRIMARY KEY AUTOINCREMENT,
  at        INTEGER NOT NULL,
  user_name TEXT NOT NULL,
  role      TEXT NOT NULL,
  method    TEXT NOT NULL,
  path      TEXT NOT NULL,
  status    INTEGER NOT NULL,
  summary   TEXT NOT NULL DEFAULT ''
);
CREATE TRIGGER audit_no_update BEFORE UPDATE ON audit BEGIN SELECT RAISE(ABORT, 'audit is append-only'); END;
CREATE TRIGGER audit_no_delete BEFORE DELETE ON audit BEGIN SELECT RAISE(ABORT, 'audit is append-only'); END;

CREATE TABLE users (
  name       TEXT PRIMARY KEY CHECK (name <> ''),
  role       TEXT NOT NULL,
  token_hash TEXT NOT NULL,
  created_at INTEGER NOT NULL,
  revoked_at INTEGER
);
CREATE UNIQUE INDEX users_token ON users (token_hash) WHERE revoked_at IS NULL;

CREATE TABLE kv (
  key        TEXT PRIMARY KEY,
  value      TEXT NOT NULL CHECK (json_valid(value)),
  updated_at INTEGER NOT NULL
);
)sql";

// v2: observations and samplings (tray checks, water quality, stock estimates).
const char* const kV2 = R"sql(
CREATE TABLE observations (
  id      INTEGER PRIMARY KEY AUTOINCREMENT,
  pond    TEXT NOT NULL CHECK (pond <> ''),
  zone    TEXT,
  kind    TEXT NOT NULL CHECK (kind <> ''),
  value   REAL NOT NULL,
  at      INTEGER NOT NULL,
  source  TEXT NOT NULL DEFAULT '',
  by_user TEXT NOT NULL DEFAULT ''
);
CREATE INDEX observations_pond ON observations (pond, kind, at);

CREATE TABLE samplings (
  id      INTEGER PRIMARY KEY AUTOINCREMENT,
  pond    TEXT NOT NULL CHECK (pond <> ''),
  at      INTEGER NOT NULL,
  count   INTEGER NOT NULL CHECK (count > 0),
  abw_g   REAL NOT NULL CHECK (abw_g > 0),
  by_user TEXT NOT NULL DEFAULT '',
  local_day TEXT NOT NULL CHECK (local_day GLOB '[0-9][0-9][0-9][0-9]-[0-9][0-9]-[0-9][0-9]')
);
CREATE INDEX samplings_pond ON samplings (pond, at);
)sql";

// v3: downsampled dispenser state history; the FCR report's index on dose end times.
const char* const kV3 = R"sql(
CREATE TABLE state_samples (
  dispenser TEXT NOT NULL,
  at        INTEGER NOT NULL,
  hopper_g  REAL,
  mass_g    REAL,
  online    INTEGER NOT NULL CHECK (online IN (0, 1)),
  PRIMARY KEY (dispenser, at)
) WITHOUT ROWID;
CREATE INDEX state_samples_at ON state_samples (at);
CREATE INDEX doses_finished ON doses (pond, finished_at) WHERE finished_at IS NOT NULL;
)sql";

// v4: audit retention and coalescing (issue 17). The table stays append-only in spirit: an UPDATE may only grow
// a row's repeat count (and move its last_at), a DELETE only takes rows older than the retention watermark
// that Store::prune_audit records in kv 'audit.pruned_before' in the same transaction.
const char* const kV4 = R"sql(
ALTER TABLE audit ADD COLUMN address TEXT NOT NULL DEFAULT '';
ALTER TABLE audit ADD COLUMN repeats INTEGER NOT NULL DEFAULT 1 CHECK (repeats >= 1);
ALTER TABLE audit ADD COLUMN last_at INTEGER;
CREATE INDEX audit_at ON audit (at);
CREATE INDEX audit_anonymous ON audit (address, id) WHERE address <> '';
DROP TRIGGER audit_no_update;
DROP TRIGGER audit_no_delete;
CREATE TRIGGER audit_no_update BEFORE UPDATE ON audit
WHEN NEW.id IS NOT OLD.id OR NEW.at IS NOT OLD.at OR NEW.user_name IS NOT OLD.user_name
  OR NEW.role IS NOT OLD.role OR NEW.method IS NOT OLD.method OR NEW.path IS NOT OLD.path
  OR NEW.status IS NOT OLD.status OR NEW.summary IS NOT OLD.summary OR NEW.address IS NOT OLD.address
  OR NEW.repeats < OLD.repeats
BEGIN SELECT RAISE(ABORT, 'audit is append-only (only a repeat count may grow)'); END;
CREATE TRIGGER audit_no_delete BEFORE DELETE ON audit
WHEN OLD.at >= coalesce((SELECT CAST(value AS INTEGER) FROM kv WHERE key = 'audit.pruned_before'), -9223372036854775808)
BEGIN SELECT RAISE(ABORT, 'audit is append-only (rows go only when older than the retention)'); END;
)sql";

// v5: request_id scoped per user (issue 17): the idempotency key is unique per requested_by, as a payment API
// scopes it per account, so one user's key never returns another's dose. SQLite cannot drop a column's UNIQUE,
// so the table is rebuilt (same columns and checks, same indexes), keeping AUTOINCREMENT's high-water mark: ids
// go to the units, which refuse one they have seen, so a rebuilt table must not hand out max(id)+1 again.
const char* const kV5 = R"sql(
CREATE TABLE doses_v5 (
  id           INTEGER PRIMARY KEY AUTOINCREMENT CHECK (id BETWEEN 1 AND 4294967295),
  pond         TEXT NOT NULL CHECK (pond <> ''),
  zone         TEXT NOT NULL,
  dispenser    TEXT NOT NULL CHECK (dispenser <> ''),
  bus          TEXT NOT NULL,
  unit_id      INTEGER NOT NULL CHECK (unit_id BETWEEN 1 AND 247),
  meal_run     INTEGER REFERENCES meal_runs (id),
  target_g     REAL NOT NULL CHECK (target_g > 0),
  delivered_g  REAL,
  error_g      REAL,
  controller   TEXT NOT NULL,
  status       TEXT NOT NULL DEFAULT 'pending'
               CHECK (status IN ('pending','sent','running','delivered','aborted','failed','lost')),
  fault        TEXT NOT NULL DEFAULT '',
  requested_by TEXT NOT NULL,
  request_id   TEXT,  -- unique per requested_by (below); NULLs are distinct: unique only when given
  created_at   INTEGER NOT NULL,
  sent_at      INTEGER,
  started_at   INTEGER,
  finished_at  INTEGER,
  local_day    TEXT NOT NULL CHECK (local_day GLOB '[0-9][0-9][0-9][0-9]-[0-9][0-9]-[0-9][0-9]'),
  CHECK ((status IN ('delivered','aborted','failed','lost')) = (finished_at IS NOT NULL)),
  CHECK (status <> 'sent' OR sent_at IS NOT NULL),
  CHECK (status <> 'running' OR started_at IS NOT NULL),
  CHECK ((delivered_g IS NULL) = (error_g IS NULL)),
  UNIQUE (requested_by, request_id)
);
INSERT INTO doses_v5 SELECT id, pond, zone, dispenser, bus, unit_id, meal_run, target_g, delivered_g, error_g,
  controller, status, fault, requested_by, request_id, created_at, sent_at, started_at, finished_at, local_day
  FROM doses;
DELETE FROM sqlite_sequence WHERE name = 'doses_v5';
INSERT INTO sqlite_sequence (name, seq) SELECT 'doses_v5', seq FROM sqlite_sequence WHERE name = 'doses';
DROP TABLE doses;
ALTER TABLE doses_v5 RENAME TO doses;
CREATE INDEX doses_unfinished ON doses (id) WHERE status IN ('pending','sent','running');
CREATE INDEX doses_meal ON doses (meal_run) WHERE meal_run IS NOT NULL;
CREATE INDEX doses_day ON doses (local_day, pond);
CREATE INDEX doses_dispenser ON doses (dispenser, id);
CREATE INDEX doses_finished ON doses (pond, finished_at) WHERE finished_at IS NOT NULL;
)sql";

// v6: why a dose ended as it did, in words (a bridge's refusal, a lost command), beside its fault code.
const char* const kV6 = R"sql(
ALTER TABLE doses ADD COLUMN reason TEXT NOT NULL DEFAULT '';
)sql";

// v7: meal outcomes that tell the truth (issue 14): a meal ends short or stopped as well. SQLite cannot change a
// CHECK, so meal_runs is rebuilt (same columns, constraints and index, AUTOINCREMENT's mark kept). doses refer to
// meal_runs (id): the rebuild runs with foreign keys off, and migrate() checks them before it commits.
const char* const kV7 = R"sql(
CREATE TABLE meal_runs_v7 (
  id           INTEGER PRIMARY KEY AUTOINCREMENT,
  pond         TEXT NOT NULL CHECK (pond <> ''),
  meal         TEXT NOT NULL CHECK (meal <> ''),
  local_date   TEXT NOT NULL CHECK (local_date GLOB '[0-9][0-9][0-9][0-9]-[0-9][0-9]-[0-9][0-9]'),
  local_time   TEXT NOT NULL DEFAULT '',
  scheduled_at INTEGER NOT NULL,
  planned_g    REAL NOT NULL CHECK (planned_g >= 0),
  plan_json    TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(plan_json)),
  status       TEXT NOT NULL DEFAULT 'pending'
               CHECK (status IN ('pending','running','done','held','skipped','missed','short','stopped')),
  reason       TEXT NOT NULL DEFAULT '',
  created_at   INTEGER NOT NULL,
  updated_at   INTEGER NOT NULL,
  started_at   INTEGER,
  finished_at  INTEGER,
  UNIQUE (pond, meal, local_date)
);
INSERT INTO meal_runs_v7 SELECT id, pond, meal, local_date, local_time, scheduled_at, planned_g, plan_json, status,
  reason, created_at, updated_at, started_at, finished_at FROM meal_runs;
DELETE FROM sqlite_sequence WHERE name = 'meal_runs_v7';
INSERT INTO sqlite_sequence (name, seq) SELECT 'meal_runs_v7', seq FROM sqlite_sequence WHERE name = 'meal_runs';
DROP TABLE meal_runs;
ALTER TABLE meal_runs_v7 RENAME TO meal_runs;
CREATE INDEX meal_runs_date ON meal_runs (local_date, pond);
)sql";

// v8: trends at the units' rate (issue 16): every sample in trend_raw, per-minute and per-hour aggregates
// (the rules and their reasons: store.hpp). A dispenser is a small integer here (trend_series): 5,000 rows/s
// of a text key would double the table. WITHOUT ROWID on (series, time): one B-tree, and a dispenser's day is
// one range of it. No new dose index: a dispenser's day is served by doses_day (list_doses keeps the planner on
// it), a pond's or a status's page by walking the ids down. Each index keyed by pond, dispenser or status costs
// a page write per key per batch: measured, doses (pond, id) and (status, id) took the group commit from about
// 9,000 to 5,300 dose records/s on this machine, and a partial index of the rare statuses is not chosen by
// SQLite's planner for a bound status.
const char* const kV8 = R"sql(
CREATE TABLE trend_series (
  id        INTEGER PRIMARY KEY,
  dispenser TEXT NOT NULL UNIQUE CHECK (dispenser <> '')
);
CREATE TABLE trend_raw (
  series   INTEGER NOT NULL,
  at       INTEGER NOT NULL,
  mass_g   REAL,
  hopper_g REAL,
  online   INTEGER NOT NULL CHECK (online IN (0, 1)),
  PRIMARY KEY (series, at)
) WITHOUT ROWID;
CREATE TABLE trend_minute (
  series      INTEGER NOT NULL,
  bucket      INTEGER NOT NULL,  -- the minute's start, ms
  n           INTEGER NOT NULL CHECK (n > 0),
  online_n    INTEGER NOT NULL,
  mass_n      INTEGER NOT NULL,
  mass_sum    REAL NOT NULL,
  mass_min    REAL,
  mass_max    REAL,
  hopper_at   INTEGER,           -- the time of hopper_last
  hopper_last REAL,
  hopper_min  REAL,
  hopper_max  REAL,
  PRIMARY KEY (series, bucket)
) WITHOUT ROWID;
CREATE TABLE trend_hour (
  series      INTEGER NOT NULL,
  bucket      INTEGER NOT NULL,  -- the hour's start, ms
  n           INTEGER NOT NULL CHECK (n > 0),
  online_n    INTEGER NOT NULL,
  mass_n      INTEGER NOT NULL,
  mass_sum    REAL NOT NULL,
  mass_min    REAL,
  mass_max    REAL,
  hopper_at   INTEGER,
  hopper_last REAL,
  hopper_min  REAL,
  hopper_max  REAL,
  PRIMARY KEY (series, bucket)
) WITHOUT ROWID;
-- per tier: every row before before_ms has been rolled up (or dropped)
CREATE TABLE trend_marks (
  tier      TEXT PRIMARY KEY CHECK (tier IN ('raw', 'minute', 'hour')),
  before_ms INTEGER NOT NULL
);
)sql";

// Issue 20: a dose the bridge started from its held plan while the gateway was away says so.
const char* const kV9 = R"sql(
ALTER TABLE doses ADD COLUMN started_by TEXT NOT NULL DEFAULT 'gateway' CHECK (started_by IN ('gateway', 'line'));
)sql";

// v10 (issue 16): the raw tier's per-minute summary. A
// dispenser's day at minute resolution read the last hour's 18,000 raw samples (5 Hz) one by one, the slowest
// query of bench_store's year (p99 24 to 50 ms); it reads the summary's 60 rows instead. Derived from trend_raw by
// the writer in the same batch (each sample it inserts added to its minute), deleted with the raw rows when they
// are rolled into trend_minute, so a sample is still counted in one tier only (trend_raw_minute is not a tier).
//
// And doses rebuilt (same columns, rows, indexes and AUTOINCREMENT mark) with its status rules written as chains of
// "=" instead of IN lists: SQLite evaluates an IN list of more than two constants through an ephemeral table (a
// temporary B-tree with its own page cache, OpenEphemeral in EXPLAIN), built again by every statement that checks it.
// Every dose write checked three (the two status CHECKs, the unfinished index's WHERE, old row and new): profiled in
// bench_store's group commit, opening and closing them was about a third of the writer's time for a dose record.
const char* const kV10 = R"sql(
CREATE TABLE doses_v10 (
  id           INTEGER PRIMARY KEY AUTOINCREMENT CHECK (id BETWEEN 1 AND 4294967295),
  pond         TEXT NOT NULL CHECK (pond <> ''),
  zone         TEXT NOT NULL,
  dispenser    TEXT NOT NULL CHECK (dispenser <> ''),
  bus          TEXT NOT NULL,
  unit_id      INTEGER NOT NULL CHECK (unit_id BETWEEN 1 AND 247),
  meal_run     INTEGER REFERENCES meal_runs (id),
  target_g     REAL NOT NULL CHECK (target_g > 0),
  delivered_g  REAL,
  error_g      REAL,
  controller   TEXT NOT NULL,
  status       TEXT NOT NULL DEFAULT 'pending'
               CHECK (status = 'pending' OR status = 'sent' OR status = 'running' OR status = 'delivered' OR
                      status = 'aborted' OR status = 'failed' OR status = 'lost'),
  fault        TEXT NOT NULL DEFAULT '',
  requested_by TEXT NOT NULL,
  request_id   TEXT,  -- unique per requested_by (below); NULLs are distinct: unique only when given
  created_at   INTEGER NOT NULL,
  sent_at      INTEGER,
  started_at   INTEGER,
  finished_at  INTEGER,
  local_day    TEXT NOT NULL CHECK (local_day GLOB '[0-9][0-9][0-9][0-9]-[0-9][0-9]-[0-9][0-9]'),
  reason       TEXT NOT NULL DEFAULT '',
  started_by   TEXT NOT NULL DEFAULT 'gateway' CHECK (started_by = 'gateway' OR started_by = 'line'),
  CHECK ((status = 'delivered' OR status = 'aborted' OR status = 'failed' OR status = 'lost') =
         (finished_at IS NOT NULL)),
  CHECK (status <> 'sent' OR sent_at IS NOT NULL),
  CHECK (status <> 'running' OR started_at IS NOT NULL),
  CHECK ((delivered_g IS NULL) = (error_g IS NULL)),
  UNIQUE (requested_by, request_id)
);
INSERT INTO doses_v10 SELECT id, pond, zone, dispenser, bus, unit_id, meal_run, target_g, delivered_g, error_g,
  controller, status, fault, requested_by, request_id, created_at, sent_at, started_at, finished_at, local_day, reason,
  started_by FROM doses;
DELETE FROM sqlite_sequence WHERE name = 'doses_v10';
INSERT INTO sqlite_sequence (name, seq) SELECT 'doses_v10', seq FROM sqlite_sequence WHERE name = 'doses';
DROP TABLE doses;
ALTER TABLE doses_v10 RENAME TO doses;
-- the same WHERE, word for word, in Store::unfinished_doses: SQLite uses a partial index for a query that says so
CREATE INDEX doses_unfinished ON doses (id) WHERE status = 'pending' OR status = 'sent' OR status = 'running';
CREATE INDEX doses_meal ON doses (meal_run) WHERE meal_run IS NOT NULL;
CREATE INDEX doses_day ON doses (local_day, pond);
CREATE INDEX doses_dispenser ON doses (dispenser, id);
CREATE INDEX doses_finished ON doses (pond, finished_at) WHERE finished_at IS NOT NULL;
CREATE TABLE trend_raw_minute (
  series      INTEGER NOT NULL,
  bucket      INTEGER NOT NULL,  -- the minute's start, ms
  n           INTEGER NOT NULL CHECK (n > 0),
  online_n    INTEGER NOT NULL,
  mass_n      INTEGER NOT NULL,
  mass_sum    REAL NOT NULL,
  mass_min    REAL,
  mass_max    REAL,
  hopper_at   INTEGER,
  hopper_last REAL,
  hopper_min  REAL,
  hopper_max  REAL,
  PRIMARY KEY (series, bucket)
) WITHOUT ROWID;
)sql";

}  // namespace

const char* const kTrendRawMinuteRebuild = R"sql(
DELETE FROM trend_raw_minute;
INSERT INTO trend_raw_minute (series, bucket, n, online_n, mass_n, mass_sum, mass_min, mass_max, hopper_at,
                              hopper_min, hopper_max)
  SELECT series, (at / 60000) * 60000, count(*), sum(online), count(mass_g), total(mass_g), min(mass_g), max(mass_g),
         max(CASE WHEN hopper_g IS NOT NULL THEN at END), min(hopper_g), max(hopper_g)
  FROM trend_raw GROUP BY series, (at / 60000) * 60000;
UPDATE trend_raw_minute SET hopper_last = (SELECT r.hopper_g FROM trend_raw r WHERE r.series = trend_raw_minute.series
                                           AND r.at = trend_raw_minute.hopper_at)
  WHERE hopper_at IS NOT NULL;
)sql";

namespace {
const std::string kV10All = std::string(kV10) + kTrendRawMinuteRebuild;

// Issue 14: outgoing webhooks. The endpoints (from the farm config or the API; the secret is the HMAC
// key, so it is kept as given and never answered back), the queue of deliveries not yet made (a
// restart resends them) and every attempt made, kept as a history the API lists. Times of the queue
// and of the attempts are real (system) time: a receiver checks the signature's timestamp against
// its own clock, and the backoff is real seconds whatever the farm clock's scale.
const char* const kV11 = R"sql(
CREATE TABLE webhook_endpoints (
  id          TEXT PRIMARY KEY CHECK (id <> ''),
  url         TEXT NOT NULL CHECK (url <> ''),
  secret      TEXT NOT NULL CHECK (length(secret) >= 16),
  events_json TEXT NOT NULL DEFAULT '[]' CHECK (json_valid(events_json)),
  enabled     INTEGER NOT NULL DEFAULT 1 CHECK (enabled IN (0, 1)),
  description TEXT NOT NULL DEFAULT '',
  source      TEXT NOT NULL CHECK (source IN ('config', 'api')),
  created_at  INTEGER NOT NULL,
  updated_at  INTEGER NOT NULL
);
CREATE TABLE webhook_queue (
  id          INTEGER PRIMARY KEY AUTOINCREMENT,
  endpoint    TEXT NOT NULL CHECK (endpoint <> ''),
  delivery_id TEXT NOT NULL CHECK (delivery_id <> ''),
  event_id    INTEGER NOT NULL,
  type        TEXT NOT NULL CHECK (type <> ''),
  body        TEXT NOT NULL CHECK (json_valid(body)),
  attempts    INTEGER NOT NULL DEFAULT 0 CHECK (attempts >= 0),
  next_at     INTEGER NOT NULL,
  created_at  INTEGER NOT NULL,
  UNIQUE (endpoint, delivery_id)
);
CREATE INDEX webhook_queue_due ON webhook_queue (next_at);
CREATE TABLE webhook_deliveries (
  id          INTEGER PRIMARY KEY AUTOINCREMENT,
  endpoint    TEXT NOT NULL CHECK (endpoint <> ''),
  delivery_id TEXT NOT NULL,
  event_id    INTEGER NOT NULL,
  type        TEXT NOT NULL,
  attempt     INTEGER NOT NULL CHECK (attempt >= 0),
  status_code INTEGER,
  error       TEXT NOT NULL DEFAULT '',
  outcome     TEXT NOT NULL CHECK (outcome IN ('delivered', 'retry', 'gave_up', 'dropped')),
  at          INTEGER NOT NULL,
  duration_ms INTEGER NOT NULL DEFAULT 0 CHECK (duration_ms >= 0)
);
CREATE INDEX webhook_deliveries_endpoint ON webhook_deliveries (endpoint, id);
)sql";

// Issue 18: the firmware images an admin uploaded (the bytes as hex: an image is at most the 39 KB
// slot, and TEXT keeps the store's one binding path) and the roll-outs, each one JSON document
// rewritten at every step so a restarted gateway resumes it where it stood.
const char* const kV12 = R"sql(
CREATE TABLE firmware_images (
  id          TEXT PRIMARY KEY CHECK (id <> ''),
  image_hex   TEXT NOT NULL CHECK (length(image_hex) % 2 = 0 AND length(image_hex) > 0),
  meta_json   TEXT NOT NULL CHECK (json_valid(meta_json)),
  created_at  INTEGER NOT NULL
);
CREATE TABLE firmware_rollouts (
  id          INTEGER PRIMARY KEY AUTOINCREMENT,
  state_json  TEXT NOT NULL CHECK (json_valid(state_json)),
  active      INTEGER NOT NULL CHECK (active IN (0, 1)),
  created_at  INTEGER NOT NULL,
  updated_at  INTEGER NOT NULL
);
)sql";
}  // namespace

const std::vector<Migration>& migrations() {
    static const std::vector<Migration> list = {
        {1, "doses, meal runs, events, audit, users, kv", kV1},
        {2, "observations, samplings", kV2},
        {3, "state samples, dose end-time index", kV3},
        {4, "audit retention and coalescing", kV4},
        {5, "request_id unique per user", kV5},
        {6, "dose reason", kV6},
        {7, "meal outcomes short and stopped", kV7, true},
        {8, "trends at the units' rate", kV8},
        {9, "dose started_by (gateway or line)", kV9},
        {10, "dose rules without IN lists; the raw trend tier's per-minute summary", kV10All.c_str(), true},
        {11, "webhook endpoints, queue and deliveries", kV11},
        {12, "firmware images and roll-outs", kV12},
    };
    return list;
}

int latest_schema_version() { return migrations().back().version; }

int migrate(sql::Db& db, int target) {
    const int latest = latest_schema_version();
    if (target < 0) target = latest;
    int version = static_cast<int>(db.query_int("PRAGMA user_version"));
    if (version > target) {
        throw StoreError(ErrorCode::kSchema, "store: database schema version " + std::to_string(version) +
                                                 " is newer than this build knows (" + std::to_string(latest) +
                                                 "); run a newer gateway or restore a matching backup");
    }
    for (const Migration& m : migrations()) {
        if (m.version <= version || m.version > target) continue;
        // A table rebuild (SQLite's twelve steps): foreign keys off outside the transaction (the pragma is a
        // no-op inside one), checked before the commit, put back as they were whatever happens.
        const bool fk_on = m.rebuilds_table && db.query_int("PRAGMA foreign_keys") == 1;
        if (fk_on) db.exec("PRAGMA foreign_keys = OFF");
        struct FkBack {
            sql::Db& db;
            bool on;
            ~FkBack() {
                if (!on) return;
                try {
                    db.exec("PRAGMA foreign_keys = ON");
                } catch (...) {  // a destructor does not throw; the next open sets it again
                }
            }
        } fk_back{db, fk_on};
        try {
            sql::Txn txn(db);
            db.exec(m.sql);
            if (m.rebuilds_table) {
                sql::Stmt fk(db, "PRAGMA foreign_key_check");
                if (fk.step())
                    throw StoreError(ErrorCode::kCorrupt,
                                     "a row of " + fk.col_text(0) + " refers to a missing " + fk.col_text(2) + " row");
            }
            // user_version lives in the database header and is part of the transaction: a
            // migration and its version number are committed together or not at all.
            db.exec("PRAGMA user_version = " + std::to_string(m.version));
            txn.commit();
        } catch (const StoreError& e) {
            throw StoreError(e.code(), "store: migration " + std::to_string(m.version) + " (" + m.description +
                                           ") failed: " + e.what());
        }
        version = m.version;
    }
    return version;
}

}  // namespace feeder::store
