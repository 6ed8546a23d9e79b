// Token file checks (mode 600, one word) and atomic output files.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <sys/stat.h>
#include <unistd.h>

#include "feeder/ctl/files.hpp"
#include "feeder/ctl/url.hpp"

using namespace feeder::ctl;
namespace fs = std::filesystem;

namespace {

class CtlFiles : public ::testing::Test {
protected:
    void SetUp() override {
        dir_ = fs::temp_directory_path() / ("feederctl-test-" + std::to_string(::getpid()) + "-" +
                                            ::testing::UnitTest::GetInstance()->current_test_info()->name());
        fs::remove_all(dir_);
        fs::create_directories(dir_);
    }
    void TearDown() override { fs::remove_all(dir_); }

    std::string write(const std::string& name, const std::string& text, mode_t mode) {
        std::string p = (dir_ / name).string();
        std::ofstream(p) << text;
        ::chmod(p.c_str(), mode);
        return p;
    }
    static std::string slurp(const std::string& p) {
        std::ifstream f(p);
        return std::string(std::istreambuf_iterator<char>(f), {});
    }
    std::size_t entries() const { return static_cast<std::size_t>(std::distance(fs::directory_iterator(dir_), {})); }

    fs::path dir_;
};

}  // namespace

TEST_F(CtlFiles, TokenFileMode600IsReadAndTrimmed) {
    EXPECT_EQ(read_token_file(write("t", "  s3cr3t-token\n", 0600)), "s3cr3t-token");
    EXPECT_EQ(read_token_file(write("t4", "tok", 0400)), "tok");
}

TEST_F(CtlFiles, TokenFileReadableByOthersIsRefusedWithChmodAdvice) {
    for (mode_t mode : {0644, 0640, 0604, 0660, 0602}) {
        const std::string p = write("t", "tok", mode);
        try {
            read_token_file(p);
            FAIL() << "mode " << std::oct << mode;
        } catch (const UsageError& e) {
            EXPECT_NE(std::string(e.what()).find("chmod 600 " + p), std::string::npos) << e.what();
        }
    }
}

TEST_F(CtlFiles, BadTokenFiles) {
    EXPECT_THROW(read_token_file((dir_ / "missing").string()), UsageError);
    EXPECT_THROW(read_token_file(write("empty", " \n", 0600)), UsageError);
    EXPECT_THROW(read_token_file(write("two", "a b\n", 0600)), UsageError);
    EXPECT_THROW(read_token_file(write("crlf", "a\r\nInjected: x", 0600)), UsageError);
    ::chmod(dir_.c_str(), 0700);
    EXPECT_THROW(read_token_file(dir_.string()), UsageError);  // a folder is not a token file
}

TEST_F(CtlFiles, AtomicWriteReplacesTheFileAndLeavesNoTemporary) {
    const std::string p = write("doses.csv", "old\n", 0644);
    write_file_atomically(p, "id,target_g\n1,120.0\n");
    EXPECT_EQ(slurp(p), "id,target_g\n1,120.0\n");
    EXPECT_EQ(entries(), 1u);
    struct stat st {};
    ASSERT_EQ(::stat(p.c_str(), &st), 0);
    const mode_t mask = ::umask(0);
    ::umask(mask);
    EXPECT_EQ(st.st_mode & 0777, 0666 & ~mask);  // not mkstemp's 0600
}

TEST_F(CtlFiles, FailedAtomicWriteKeepsTheOldStateAndCleansUp) {
    // rename over a non-empty folder fails after the data was written to the temporary file
    fs::create_directories(dir_ / "taken" / "x");
    EXPECT_THROW(write_file_atomically((dir_ / "taken").string(), "data"), std::runtime_error);
    EXPECT_TRUE(fs::is_directory(dir_ / "taken"));
    EXPECT_EQ(entries(), 1u);  // the temporary file was removed
    EXPECT_THROW(write_file_atomically((dir_ / "no" / "such" / "dir.csv").string(), "data"), std::runtime_error);
}
