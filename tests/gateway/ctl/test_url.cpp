// --url parsing (http only, IPv6, proxy prefix) and request-target encoding.
#include <gtest/gtest.h>

#include "feeder/ctl/url.hpp"

using namespace feeder::ctl;

TEST(CtlUrl, HostPortAndDefaults) {
    const Endpoint e = parse_endpoint("http://10.0.0.5:8080");
    EXPECT_EQ(e.host, "10.0.0.5");
    EXPECT_EQ(e.port, "8080");
    EXPECT_EQ(e.base_path, "");
    EXPECT_EQ(e.host_header(), "10.0.0.5:8080");
    EXPECT_EQ(e.authority(), "10.0.0.5:8080");

    const Endpoint d = parse_endpoint("http://gateway.farm/");
    EXPECT_EQ(d.port, "80");
    EXPECT_EQ(d.host_header(), "gateway.farm");  // port 80 is left out of Host
    EXPECT_EQ(d.base_path, "");

    // what operators type without a scheme
    EXPECT_EQ(parse_endpoint("127.0.0.1:9000").port, "9000");
}

TEST(CtlUrl, Ipv6Literal) {
    const Endpoint e = parse_endpoint("http://[fd00::5]:8080");
    EXPECT_EQ(e.host, "fd00::5");
    EXPECT_EQ(e.host_header(), "[fd00::5]:8080");
    EXPECT_EQ(e.authority(), "[fd00::5]:8080");
}

TEST(CtlUrl, ProxyPrefixKeptAndApiBaseNotDoubled) {
    EXPECT_EQ(parse_endpoint("http://proxy/feeder/").base_path, "/feeder");
    EXPECT_EQ(parse_endpoint("http://gw:8080/api/v1").base_path, "");
    EXPECT_EQ(parse_endpoint("http://proxy/feeder/api/v1/").base_path, "/feeder");
}

TEST(CtlUrl, RefusedUrlsSayWhy) {
    try {
        parse_endpoint("https://gw.farm");
        FAIL();
    } catch (const UsageError& e) {
        EXPECT_NE(std::string(e.what()).find("reverse proxy"), std::string::npos) << e.what();
    }
    EXPECT_THROW(parse_endpoint("ftp://gw"), UsageError);
    EXPECT_THROW(parse_endpoint("http://:8080"), UsageError);
    EXPECT_THROW(parse_endpoint("http://gw:0"), UsageError);
    EXPECT_THROW(parse_endpoint("http://gw:65536"), UsageError);
    EXPECT_THROW(parse_endpoint("http://gw:80a"), UsageError);
    EXPECT_THROW(parse_endpoint("http://user:pw@gw"), UsageError);
    EXPECT_THROW(parse_endpoint("http://gw/?x=1"), UsageError);
    EXPECT_THROW(parse_endpoint("http://[fd00::5"), UsageError);
}

TEST(CtlUrl, PercentEncodingOfIdsAndQueryValues) {
    EXPECT_EQ(percent_encode("p-1_a.b~"), "p-1_a.b~");
    EXPECT_EQ(percent_encode("a b/c?d&e=f"), "a%20b%2Fc%3Fd%26e%3Df");
    EXPECT_EQ(percent_encode("Tôm"), "T%C3%B4m");
    EXPECT_EQ(segment("../x"), "/..%2Fx");
}

TEST(CtlUrl, TargetAddsOnlyGivenParametersInOrder) {
    Target t("/doses");
    t.param("pond", std::optional<std::string>("p 1"))
        .param("zone", std::nullopt)
        .param("from", "2026-03-01T06:00:00+07:00");
    EXPECT_EQ(t.str(), "/doses?pond=p%201&from=2026-03-01T06%3A00%3A00%2B07%3A00");
    EXPECT_EQ(Target("/farm").param("x", std::nullopt).str(), "/farm");
}
