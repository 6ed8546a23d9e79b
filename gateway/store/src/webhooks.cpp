// Webhook endpoints, the queue of deliveries not made yet, and the history of attempts (issue 14).
#include <nlohmann/json.hpp>

#include "internal.hpp"

namespace feeder::store {

using namespace detail;

namespace {

const char* const kEndpointColumns =
    "id, url, secret, events_json, enabled, description, source, created_at, updated_at";

WebhookEndpoint read_endpoint(const sql::Stmt& st) {
    WebhookEndpoint e;
    e.id = st.col_text(0);
    e.url = st.col_text(1);
    e.secret = st.col_text(2);
    e.events = nlohmann::json::parse(st.col_text(3)).get<std::vector<std::string>>();
    e.enabled = st.col_int(4) != 0;
    e.description = st.col_text(5);
    e.source = st.col_text(6);
    e.created_at_ms = st.col_int(7);
    e.updated_at_ms = st.col_int(8);
    return e;
}

const char* const kJobColumns = "id, endpoint, delivery_id, event_id, type, body, attempts, next_at, created_at";

WebhookJob read_job(const sql::Stmt& st) {
    WebhookJob j;
    j.id = st.col_int(0);
    j.endpoint = st.col_text(1);
    j.delivery_id = st.col_text(2);
    j.event_id = st.col_int(3);
    j.type = st.col_text(4);
    j.body = st.col_text(5);
    j.attempts = static_cast<int>(st.col_int(6));
    j.next_at_ms = st.col_int(7);
    j.created_at_ms = st.col_int(8);
    return j;
}

const char* const kDeliveryColumns =
    "id, endpoint, delivery_id, event_id, type, attempt, status_code, error, outcome, at, duration_ms";

WebhookDelivery read_delivery(const sql::Stmt& st) {
    WebhookDelivery d;
    d.id = st.col_int(0);
    d.endpoint = st.col_text(1);
    d.delivery_id = st.col_text(2);
    d.event_id = st.col_int(3);
    d.type = st.col_text(4);
    d.attempt = static_cast<int>(st.col_int(5));
    if (auto c = st.col_opt_int(6)) d.status_code = static_cast<int>(*c);
    d.error = st.col_text(7);
    d.outcome = st.col_text(8);
    d.at_ms = st.col_int(9);
    d.duration_ms = st.col_int(10);
    return d;
}

void insert_delivery(sql::Db& db, const WebhookDelivery& d) {
    db.prepare(
          "INSERT INTO webhook_deliveries (endpoint, delivery_id, event_id, type, attempt, status_code, error, "
          "outcome, at, duration_ms) VALUES (?,?,?,?,?,?,?,?,?,?)")
        .bind_all(d.endpoint, d.delivery_id, d.event_id, d.type, d.attempt, d.status_code, d.error, d.outcome, d.at_ms,
                  d.duration_ms)
        .run();
}

void check_endpoint(const WebhookEndpoint& e) {
    check_nonempty(e.id, "webhooks", "id");
    check_nonempty(e.url, "webhooks", "url");
    if (e.secret.size() < 16) invalid("webhooks: secret of " + quoted(e.id) + " must be at least 16 characters");
}

}  // namespace

void Store::add_webhook(const WebhookEndpoint& e) {
    check_endpoint(e);
    write("webhooks: add " + quoted(e.id), [&](sql::Db& db) {
        sql::Stmt q(db, "SELECT 1 FROM webhook_endpoints WHERE id = ?");
        q.bind(1, e.id);
        if (q.step()) conflict("webhooks: " + quoted(e.id) + " already exists");
        db.prepare(std::string("INSERT INTO webhook_endpoints (") + kEndpointColumns + ") VALUES (?,?,?,?,?,?,?,?,?)")
            .bind_all(e.id, e.url, e.secret, nlohmann::json(e.events).dump(), e.enabled, e.description, e.source,
                      e.created_at_ms, e.updated_at_ms)
            .run();
    });
}

void Store::update_webhook(const WebhookEndpoint& e) {
    check_endpoint(e);
    write("webhooks: update " + quoted(e.id), [&](sql::Db& db) {
        db.prepare(
              "UPDATE webhook_endpoints SET url = ?, secret = ?, events_json = ?, enabled = ?, description = ?, "
              "updated_at = ? WHERE id = ?")
            .bind_all(e.url, e.secret, nlohmann::json(e.events).dump(), e.enabled, e.description, e.updated_at_ms, e.id)
            .run();
        if (db.changes() == 0) not_found("webhooks: no endpoint " + quoted(e.id));
    });
}

bool Store::remove_webhook(const std::string& id) {
    return write("webhooks: remove " + quoted(id), [&](sql::Db& db) {
        db.prepare("DELETE FROM webhook_queue WHERE endpoint = ?").bind_all(id).run();
        db.prepare("DELETE FROM webhook_endpoints WHERE id = ?").bind_all(id).run();
        return db.changes() > 0;
    });
}

std::optional<WebhookEndpoint> Store::get_webhook(const std::string& id) const {
    return read("webhooks: get " + quoted(id), [&](sql::Db& db) -> std::optional<WebhookEndpoint> {
        sql::Stmt st(db, std::string("SELECT ") + kEndpointColumns + " FROM webhook_endpoints WHERE id = ?");
        st.bind(1, id);
        if (!st.step()) return std::nullopt;
        return read_endpoint(st);
    });
}

std::vector<WebhookEndpoint> Store::list_webhooks() const {
    return read("webhooks: list", [&](sql::Db& db) {
        sql::Stmt st(db, std::string("SELECT ") + kEndpointColumns + " FROM webhook_endpoints ORDER BY id");
        std::vector<WebhookEndpoint> out;
        while (st.step()) out.push_back(read_endpoint(st));
        return out;
    });
}

bool Store::enqueue_webhook(const WebhookJob& j, std::size_t cap, TimeMs now_ms) {
    check_nonempty(j.endpoint, "webhook queue", "endpoint");
    check_nonempty(j.delivery_id, "webhook queue", "delivery_id");
    return write("webhook queue: add " + quoted(j.delivery_id), [&](sql::Db& db) {
        db.prepare(
              "INSERT INTO webhook_queue (endpoint, delivery_id, event_id, type, body, attempts, next_at, created_at) "
              "VALUES (?,?,?,?,?,0,?,?) ON CONFLICT (endpoint, delivery_id) DO NOTHING")
            .bind_all(j.endpoint, j.delivery_id, j.event_id, j.type, j.body, j.next_at_ms, now_ms)
            .run();
        const bool added = db.changes() > 0;
        // the endpoint's oldest beyond the cap leave the queue, each with its trace in the history
        sql::Stmt old(db, std::string("SELECT ") + kJobColumns +
                              " FROM webhook_queue WHERE endpoint = ? ORDER BY id DESC LIMIT -1 OFFSET ?");
        old.bind_all(j.endpoint, static_cast<std::int64_t>(cap));
        std::vector<WebhookJob> over;
        while (old.step()) over.push_back(read_job(old));
        for (const auto& o : over) {
            WebhookDelivery d;
            d.endpoint = o.endpoint;
            d.delivery_id = o.delivery_id;
            d.event_id = o.event_id;
            d.type = o.type;
            d.attempt = o.attempts;
            d.error = "dropped unsent: more than " + std::to_string(cap) + " deliveries queued for this endpoint";
            d.outcome = "dropped";
            d.at_ms = now_ms;
            insert_delivery(db, d);
            db.prepare("DELETE FROM webhook_queue WHERE id = ?").bind_all(o.id).run();
        }
        return added;
    });
}

std::vector<WebhookJob> Store::due_webhooks(TimeMs now_ms, std::size_t limit) const {
    return read("webhook queue: due", [&](sql::Db& db) {
        sql::Stmt st(db, std::string("SELECT ") + kJobColumns +
                             " FROM webhook_queue WHERE next_at <= ? ORDER BY next_at, id LIMIT ?");
        st.bind_all(now_ms, static_cast<std::int64_t>(limit));
        std::vector<WebhookJob> out;
        while (st.step()) out.push_back(read_job(st));
        return out;
    });
}

std::optional<TimeMs> Store::next_webhook_due() const {
    return read("webhook queue: next", [&](sql::Db& db) -> std::optional<TimeMs> {
        sql::Stmt st(db, "SELECT min(next_at) FROM webhook_queue");
        if (!st.step()) return std::nullopt;
        return st.col_opt_int(0);
    });
}

std::size_t Store::queued_webhooks() const {
    return read("webhook queue: count", [&](sql::Db& db) {
        return static_cast<std::size_t>(db.query_int("SELECT count(*) FROM webhook_queue"));
    });
}

std::size_t Store::queued_webhooks_of(const std::string& endpoint) const {
    return read("webhook queue: count " + quoted(endpoint), [&](sql::Db& db) {
        sql::Stmt st(db, "SELECT count(*) FROM webhook_queue WHERE endpoint = ?");
        st.bind(1, endpoint);
        st.step();
        return static_cast<std::size_t>(st.col_int(0));
    });
}

void Store::record_webhook_attempt(std::int64_t job_id, const WebhookDelivery& d, std::optional<TimeMs> retry_at_ms) {
    write("webhook queue: attempt " + quoted(d.delivery_id), [&](sql::Db& db) {
        insert_delivery(db, d);
        if (retry_at_ms)
            db.prepare("UPDATE webhook_queue SET attempts = attempts + 1, next_at = ? WHERE id = ?")
                .bind_all(*retry_at_ms, job_id)
                .run();
        else
            db.prepare("DELETE FROM webhook_queue WHERE id = ?").bind_all(job_id).run();
    });
}

Page<WebhookDelivery> Store::list_webhook_deliveries(const std::string& endpoint, std::size_t limit,
                                                     const std::string& cursor) const {
    check_limit(limit, "webhook deliveries");
    auto before = parse_cursor(cursor, "w", "webhook deliveries");
    Where w;
    w.add("endpoint = ?", Where::Value(endpoint));
    w.add("id < ?", before);
    return read("webhook deliveries: list", [&](sql::Db& db) {
        sql::Stmt st(db, std::string("SELECT ") + kDeliveryColumns + " FROM webhook_deliveries" + w.sql() +
                             " ORDER BY id DESC LIMIT ?");
        st.bind(w.bind(st), static_cast<std::int64_t>(limit + 1));
        Page<WebhookDelivery> page;
        while (st.step()) {
            if (page.items.size() == limit) {
                page.next_cursor = make_cursor("w", page.items.back().id);
                break;
            }
            page.items.push_back(read_delivery(st));
        }
        return page;
    });
}

}  // namespace feeder::store
