// The store's files are the owner's only (0600), whatever umask the gateway was started with (issue 17).
#include <sys/stat.h>

#include <fstream>

#include "store_test_util.hpp"

namespace feeder::store::test {
namespace {

// Sets the process umask for one test and puts the old one back.
class Umask {
public:
    explicit Umask(mode_t m) : old_(::umask(m)) {}
    ~Umask() { ::umask(old_); }
    Umask(const Umask&) = delete;
    Umask& operator=(const Umask&) = delete;

private:
    mode_t old_;
};

mode_t mode_of(const std::string& path) {
    struct stat st {};
    if (::stat(path.c_str(), &st) != 0) ADD_FAILURE() << path << " does not exist";
    return st.st_mode & 0777;
}

// Issue 17, risk: gateway.db came out 0644 when the gateway was started outside systemd. Rule: the database and
// its -wal and -shm are created 0600 even under umask 000.
TEST_F(StoreTest, FilesAreTheOwnersOnlyEvenUnderUmask000) {
    Umask open_mask(0);
    auto store = open();
    store->create_dose(dose_template());  // a write: -wal and -shm exist now
    for (const std::string suffix : {"", "-wal", "-shm"}) {
        SCOPED_TRACE(suffix);
        EXPECT_EQ(mode_of(tmp.file() + suffix), 0600u);
    }
}

// A database an older build left world-readable is tightened when opened, with its -wal and -shm.
TEST_F(StoreTest, AWorldReadableDatabaseIsTightenedOnOpen) {
    Umask open_mask(0);
    {
        auto store = open();
        store->create_dose(dose_template());
    }
    std::ofstream(tmp.file() + "-wal", std::ios::app).flush();
    for (const std::string suffix : {"", "-wal"}) ASSERT_EQ(::chmod((tmp.file() + suffix).c_str(), 0644), 0);
    auto store = open();
    EXPECT_EQ(mode_of(tmp.file()), 0600u);
    EXPECT_EQ(mode_of(tmp.file() + "-wal"), 0600u);
    EXPECT_EQ(store->get_dose(1)->dispenser, "D1");
}

}  // namespace
}  // namespace feeder::store::test
