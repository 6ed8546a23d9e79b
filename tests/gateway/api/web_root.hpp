// A throw-away dashboard build for the static-file tests, with a secret beside it to try to reach.
#pragma once

#include <filesystem>
#include <fstream>
#include <random>
#include <string>

namespace feeder::api::testing {

class WebRoot {
public:
    WebRoot() {
        std::random_device rd;
        base_ = std::filesystem::temp_directory_path() / ("feeder-web-" + std::to_string(rd()));
        root_ = base_ / "www";
        std::filesystem::create_directories(root_ / "assets");
        std::filesystem::create_directories(root_ / "docs");
        write(root_ / "index.html", "<!doctype html><title>Feeder</title>");
        write(root_ / "assets" / "app.js", "console.log('feeder');");
        write(root_ / "assets" / "app.css", "body{}");
        write(root_ / "assets" / "logo.svg", "<svg/>");
        write(root_ / "docs" / "index.html", "<p>docs</p>");
        write(root_ / ".env", "SECRET=1");
        write(base_ / "secret.txt", "root:x:0:0");
        std::filesystem::create_symlink(base_ / "secret.txt", root_ / "leak.txt");
    }
    ~WebRoot() {
        std::error_code ec;
        std::filesystem::remove_all(base_, ec);
    }
    const std::filesystem::path& root() const { return root_; }

private:
    static void write(const std::filesystem::path& p, const std::string& s) { std::ofstream(p, std::ios::binary) << s; }
    std::filesystem::path base_, root_;
};

}  // namespace feeder::api::testing
