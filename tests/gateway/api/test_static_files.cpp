// StaticFiles without sockets: MIME types, index fallback for dashboard routes, and every way out of the root refused.
#include <gtest/gtest.h>

#include "feeder/api/static_files.hpp"
#include "web_root.hpp"

namespace feeder::api {
namespace {

class StaticFilesTest : public ::testing::Test {
protected:
    testing::WebRoot web;
    StaticFiles files{web.root()};
    Response get(const std::string& target) { return files.serve(Request::make("GET", target)); }
};

TEST_F(StaticFilesTest, ServesFilesWithTheirTypes) {
    Response r = get("/");
    EXPECT_EQ(r.status, 200);
    EXPECT_EQ(r.content_type, "text/html; charset=utf-8");
    EXPECT_EQ(r.body, "<!doctype html><title>Feeder</title>");
    EXPECT_EQ(r.header("Cache-Control"), "no-cache");
    r = get("/assets/app.js");
    EXPECT_EQ(r.status, 200);
    EXPECT_EQ(r.content_type, "text/javascript; charset=utf-8");
    EXPECT_EQ(r.header("Cache-Control"), "public, max-age=3600");
    EXPECT_EQ(get("/assets/app.css").content_type, "text/css; charset=utf-8");
    EXPECT_EQ(get("/assets/logo.svg").content_type, "image/svg+xml");
    EXPECT_EQ(get("/docs").body, "<p>docs</p>");
    EXPECT_EQ(get("/docs/").body, "<p>docs</p>");
    EXPECT_EQ(get("/assets/app.js?v=3").status, 200);
    EXPECT_EQ(StaticFiles::mime_type(".WOFF2"), std::string("font/woff2"));
    EXPECT_EQ(StaticFiles::mime_type(".xyz"), std::string("application/octet-stream"));
}

TEST_F(StaticFilesTest, DashboardRoutesFallBackToIndex) {
    for (const char* route : {"/ponds", "/ponds/p1", "/dispensers/d1/calibration"}) {
        const Response r = get(route);
        EXPECT_EQ(r.status, 200) << route;
        EXPECT_EQ(r.body, "<!doctype html><title>Feeder</title>") << route;
    }
    // A missing file with an extension is a real 404, not the index.
    EXPECT_EQ(get("/assets/missing.js").status, 404);
    EXPECT_EQ(get("/favicon.ico").status, 404);
}

TEST_F(StaticFilesTest, TraversalIsRefused) {
    for (const char* bad : {"/../secret.txt", "/../../etc/passwd", "/assets/../../secret.txt", "/%2e%2e/secret.txt",
                            "/%2E%2E/%2e%2e/etc/passwd", "/..%2fsecret.txt", "/%2e%2e%2fsecret.txt",
                            "/assets/..%5c..%5csecret.txt", "/leak.txt", "/a%00.html", "/%zz"}) {
        SCOPED_TRACE(bad);
        const Response r = get(bad);
        EXPECT_EQ(r.status, 400);
        EXPECT_EQ(r.body.find("root:x"), std::string::npos);
        EXPECT_EQ(r.content_type, "application/problem+json");
    }
}

TEST_F(StaticFilesTest, HiddenFilesAndOtherMethods) {
    EXPECT_EQ(get("/.env").status, 404);
    EXPECT_EQ(get("/%2eenv").status, 404);
    const Response r = files.serve(Request::make("POST", "/index.html"));
    EXPECT_EQ(r.status, 405);
    EXPECT_EQ(r.header("Allow"), "GET");
}

TEST(StaticFilesNoRoot, EverythingIs404) {
    StaticFiles none{""};
    EXPECT_EQ(none.serve(Request::make("GET", "/index.html")).status, 404);
    EXPECT_EQ(none.serve(Request::make("GET", "/../x")).status, 400);
}

}  // namespace
}  // namespace feeder::api
