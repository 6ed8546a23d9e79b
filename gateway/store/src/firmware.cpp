// Firmware images and roll-outs (issue 18): what an admin uploaded, and each roll-out's state so a restart resumes it.
#include "internal.hpp"

namespace feeder::store {

using namespace detail;

bool Store::put_firmware_image(const FirmwareImageRow& row) {
    check_nonempty(row.id, "firmware_images", "id");
    return write("firmware: put image " + quoted(row.id), [&](sql::Db& db) {
        db.prepare("INSERT OR IGNORE INTO firmware_images (id, image_hex, meta_json, created_at) VALUES (?,?,?,?)")
            .bind_all(row.id, row.image_hex, row.meta_json, row.created_at_ms)
            .run();
        return db.changes() > 0;
    });
}

std::optional<FirmwareImageRow> Store::get_firmware_image(const std::string& id) const {
    return read("firmware: get image " + quoted(id), [&](sql::Db& db) -> std::optional<FirmwareImageRow> {
        sql::Stmt st(db, "SELECT id, image_hex, meta_json, created_at FROM firmware_images WHERE id = ?");
        st.bind(1, id);
        if (!st.step()) return std::nullopt;
        return FirmwareImageRow{st.col_text(0), st.col_text(1), st.col_text(2), st.col_int(3)};
    });
}

std::vector<FirmwareImageRow> Store::list_firmware_images() const {
    return read("firmware: list images", [&](sql::Db& db) {
        std::vector<FirmwareImageRow> out;
        sql::Stmt st(db, "SELECT id, meta_json, created_at FROM firmware_images ORDER BY created_at DESC, id");
        while (st.step()) out.push_back(FirmwareImageRow{st.col_text(0), {}, st.col_text(1), st.col_int(2)});
        return out;
    });
}

std::int64_t Store::create_rollout(const std::string& state_json, TimeMs now_ms) {
    return write("firmware: create roll-out", [&](sql::Db& db) {
        db.prepare("INSERT INTO firmware_rollouts (state_json, active, created_at, updated_at) VALUES (?,1,?,?)")
            .bind_all(state_json, now_ms, now_ms)
            .run();
        return db.last_insert_rowid();
    });
}

void Store::put_rollout(std::int64_t id, const std::string& state_json, bool active, TimeMs now_ms) {
    write("firmware: put roll-out " + std::to_string(id), [&](sql::Db& db) {
        db.prepare("UPDATE firmware_rollouts SET state_json = ?, active = ?, updated_at = ? WHERE id = ?")
            .bind_all(state_json, active, now_ms, id)
            .run();
        if (db.changes() == 0) invalid("firmware: no roll-out " + std::to_string(id));
    });
}

std::optional<std::string> Store::get_rollout(std::int64_t id) const {
    return read("firmware: get roll-out " + std::to_string(id), [&](sql::Db& db) -> std::optional<std::string> {
        sql::Stmt st(db, "SELECT state_json FROM firmware_rollouts WHERE id = ?");
        st.bind(1, id);
        if (!st.step()) return std::nullopt;
        return st.col_text(0);
    });
}

std::vector<std::string> Store::list_rollouts(bool active_only) const {
    return read("firmware: list roll-outs", [&](sql::Db& db) {
        std::vector<std::string> out;
        sql::Stmt st(db, std::string("SELECT state_json FROM firmware_rollouts") +
                             (active_only ? " WHERE active = 1" : "") + " ORDER BY id DESC");
        while (st.step()) out.push_back(st.col_text(0));
        return out;
    });
}

}  // namespace feeder::store
