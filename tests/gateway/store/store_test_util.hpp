// Shared helpers of the store tests: a unique temporary database per test and a dose template.
#pragma once

#include <gtest/gtest.h>
#include <stdlib.h>

#include <filesystem>
#include <memory>
#include <string>

#include "feeder/store/store.hpp"

namespace feeder::store::test {

// A fresh directory per test (mkdtemp), removed with everything in it (-wal, -shm) afterwards.
class TempDir {
public:
    TempDir() {
        std::string tmpl = (std::filesystem::temp_directory_path() / "feeder-store-XXXXXX").string();
        if (!mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp failed");
        dir_ = tmpl;
    }
    ~TempDir() {
        std::error_code ec;
        std::filesystem::remove_all(dir_, ec);
    }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    std::string file(const std::string& name = "store.sqlite") const { return (dir_ / name).string(); }
    const std::filesystem::path& dir() const { return dir_; }

private:
    std::filesystem::path dir_;
};

class StoreTest : public ::testing::Test {
protected:
    std::unique_ptr<Store> open(const StoreOptions& o = {}) { return Store::open(tmp.file(), o); }
    TempDir tmp;
};

constexpr TimeMs kT0 = 1'800'000'000'000;  // 2027-01-15T08:00:00Z, a fixed "now"

inline NewDose dose_template(const std::string& dispenser = "D1", double target_g = 250, TimeMs at = kT0) {
    NewDose d;
    d.pond = "P1";
    d.zone = "P1-Z1";
    d.dispenser = dispenser;
    d.bus = "rs485-0";
    d.unit_id = 1;
    d.target_g = target_g;
    d.controller = "fuzzy";
    d.requested_by = "scheduler";
    d.created_at_ms = at;
    d.local_day = "2027-01-15";
    return d;
}

// Runs f and returns the StoreError it throws (fails the test when it does not throw).
template <class F>
StoreError expect_store_error(F&& f) {
    try {
        f();
    } catch (const StoreError& e) {
        return e;
    }
    ADD_FAILURE() << "expected a StoreError";
    return StoreError(ErrorCode::kSql, "<none thrown>");
}

}  // namespace feeder::store::test
