// The bridge's dose store: file modes under any umask, and the fuzz findings (out-of-range numbers, the lock).
#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>

#include "feeder/bus/dose_store.hpp"

namespace {

namespace fs = std::filesystem;
using feeder::bus::DoseRecord;
using feeder::bus::DoseStore;

class TempDir {
public:
    TempDir() {
        std::string t = (fs::temp_directory_path() / "feeder-dose-store-XXXXXX").string();
        if (mkdtemp(t.data()) == nullptr) throw std::runtime_error("mkdtemp failed");
        path = t;
    }
    ~TempDir() {
        std::error_code ec;
        fs::remove_all(path, ec);
    }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    fs::path path;
};

mode_t mode_of(const fs::path& p) {
    struct stat st {};
    if (::stat(p.c_str(), &st) != 0) ADD_FAILURE() << p << " does not exist";
    return st.st_mode & 0777;
}

const char* const kGoodLine =
    R"({"attempts":1,"cancel":false,"controller":1,"dose_id":17,"flags":0,"line":"l","order":1,"phase":"sent",)"
    R"("seq_before":4,"target_mg":12500,"unit":3})";

// Issue 17, risk: files created 0644 when the service is started outside systemd. Rule: the state files
// (doses.jsonl, its rewrite, bridge.lock) are 0600 even under umask 000.
TEST(DoseStore, FilesAreTheOwnersOnlyEvenUnderUmask000) {
    TempDir dir;
    const mode_t old = ::umask(0);
    {
        DoseStore s(dir.path);
        DoseRecord r;
        r.line = "l";
        r.unit = 1;
        r.dose_id = 7;
        r.order = s.next_order();
        s.put(r);
    }
    { DoseStore again(dir.path); }  // the compaction's rewrite replaces doses.jsonl
    ::umask(old);
    EXPECT_EQ(mode_of(dir.path / "doses.jsonl"), 0600u);
    EXPECT_EQ(mode_of(dir.path / "bridge.lock"), 0600u);
}

// fuzz_dose_store finding: a number out of its field's range ("unit": 1e300 was undefined behaviour; -1 into the
// uint32 dose id wrapped to 4294967295) is an unreadable line, as a torn one: the last one dropped, two refused.
TEST(DoseStore, NumbersOutOfTheirFieldsRangeAreUnreadableLines) {
    for (const std::string bad : {R"("unit":1e300)", R"("unit":3.5)", R"("unit":99999999999)", R"("dose_id":-1)",
                                  R"("order":-3)", R"("controller":70000)"}) {
        SCOPED_TRACE(bad);
        TempDir dir;
        std::string line = kGoodLine;
        const std::string key = bad.substr(0, bad.find(':') + 1);
        const auto at = line.find(key);
        ASSERT_NE(at, std::string::npos);
        line.replace(at, line.find_first_of(",}", at) - at, bad);
        std::ofstream(dir.path / "doses.jsonl") << kGoodLine << "\n" << line << "\n";
        {
            DoseStore s(dir.path);  // one bad line, the last: dropped as a torn append would be
            ASSERT_EQ(s.all().size(), 1u);
            EXPECT_EQ(s.all()[0].unit, 3);
        }
        std::ofstream(dir.path / "doses.jsonl") << line << "\n" << line << "\n";
        EXPECT_THROW(DoseStore s(dir.path), std::runtime_error);
    }
}

// fuzz_dose_store finding: a file refused at open left bridge.lock locked (a throwing constructor runs no
// destructor), so the same process could never open the directory again, even once the file was repaired.
TEST(DoseStore, ARefusedFileLetsTheLockGo) {
    TempDir dir;
    std::ofstream(dir.path / "doses.jsonl") << "garbage\nmore garbage\n";
    EXPECT_THROW(DoseStore s(dir.path), std::runtime_error);
    std::ofstream(dir.path / "doses.jsonl") << kGoodLine << "\n";
    DoseStore s(dir.path);
    EXPECT_EQ(s.all().size(), 1u);
}

}  // namespace
