// openapi.json and the router agree: the same paths and methods, the same query parameters, the roles
// in each description, request bodies where the router reads one; and the embedded copy is the source.
#include <gtest/gtest.h>

#include <fstream>
#include <set>
#include <sstream>

#include "feeder/api/api.hpp"
#include "feeder/api/json_schema.hpp"

namespace feeder::api {
namespace {

const json& doc() {
    static const json d = json::parse(Api::openapi_text());
    return d;
}

std::string upper(std::string s) {
    for (auto& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    return s;
}

const json& deref(const json& j) {
    if (j.is_object() && j.contains("$ref"))
        return doc().at(json::json_pointer(j["$ref"].get<std::string>().substr(1)));
    return j;
}

TEST(OpenApi, EmbeddedCopyIsTheSource) {
    std::ifstream in(std::string(FEEDER_SOURCE_DIR) + "/gateway/api/openapi.json", std::ios::binary);
    ASSERT_TRUE(in);
    std::ostringstream os;
    os << in.rdbuf();
    EXPECT_EQ(os.str(), Api::openapi_text());
}

TEST(OpenApi, SameRoutesBothWays) {
    std::set<std::string> documented, routed;
    for (auto p = doc()["paths"].begin(); p != doc()["paths"].end(); ++p)
        for (auto m = p->begin(); m != p->end(); ++m)
            if (m.key() != "parameters" && m.key() != "summary" && m.key() != "description")
                documented.insert(upper(m.key()) + " " + p.key());
    for (const auto& r : Api::routes()) routed.insert(r.method + " " + r.path);
    for (const auto& d : documented) EXPECT_TRUE(routed.count(d)) << d << " is documented but not routed";
    for (const auto& r : routed) EXPECT_TRUE(documented.count(r)) << r << " is routed but not documented";
}

TEST(OpenApi, OperationsMatchTheRouteTable) {
    const std::map<Permission, std::string> roles = {
        {Permission::kPublic, "Roles: public (no token)."},
        {Permission::kRead, "Roles: viewer, operator, admin, integration."},
        {Permission::kIngest, "Roles: operator, admin, integration."},
        {Permission::kOperate, "Roles: operator, admin."},
        {Permission::kAdmin, "Roles: admin."},
    };
    std::set<std::string> operation_ids;
    for (const auto& r : Api::routes()) {
        SCOPED_TRACE(r.method + " " + r.path);
        std::string m = r.method;
        for (auto& c : m) c = static_cast<char>(std::tolower(c));
        const json& op = doc()["paths"][r.path][m];
        ASSERT_TRUE(op.is_object());
        EXPECT_TRUE(operation_ids.insert(op.value("operationId", "")).second) << "operationId missing or repeated";
        EXPECT_NE(op.value("description", "").find(roles.at(r.permission)), std::string::npos)
            << "description should state " << roles.at(r.permission);
        // Public operations opt out of the global bearerAuth requirement; the others keep it.
        const bool open = op.contains("security") && op["security"].empty();
        EXPECT_EQ(open, r.permission == Permission::kPublic);
        if (r.permission != Permission::kPublic) {
            EXPECT_TRUE(op["responses"].contains("401"));
            EXPECT_TRUE(op["responses"].contains("403"));
        }
        EXPECT_TRUE(op["responses"].contains("429"));
        // Query parameters: the same names as the router accepts.
        std::set<std::string> documented, path_params;
        for (const auto& p : op.value("parameters", json::array())) {
            const json& q = deref(p);
            if (q["in"] == "query") documented.insert(q["name"].get<std::string>());
            if (q["in"] == "path") path_params.insert(q["name"].get<std::string>());
        }
        EXPECT_EQ(documented, std::set<std::string>(r.query.begin(), r.query.end()));
        // Path parameters: one per {name} in the template.
        std::set<std::string> in_template;
        for (std::size_t at = r.path.find('{'); at != std::string::npos; at = r.path.find('{', at + 1))
            in_template.insert(r.path.substr(at + 1, r.path.find('}', at) - at - 1));
        EXPECT_EQ(path_params, in_template);
        EXPECT_EQ(op.contains("requestBody"), r.takes_body);
        if (r.takes_body) {
            EXPECT_TRUE(op["responses"].contains("400"));
            EXPECT_TRUE(op["responses"].contains("413"));
            EXPECT_TRUE(op["responses"].contains("415"));
        }
    }
}

TEST(OpenApi, ProblemResponsesUseProblemJson) {
    for (auto r = doc()["components"]["responses"].begin(); r != doc()["components"]["responses"].end(); ++r) {
        SCOPED_TRACE(r.key());
        ASSERT_TRUE(r->contains("content"));
        EXPECT_EQ((*r)["content"]["application/problem+json"]["schema"]["$ref"], "#/components/schemas/Problem");
    }
    EXPECT_EQ(doc()["components"]["securitySchemes"]["bearerAuth"]["scheme"], "bearer");
    EXPECT_EQ(doc()["security"][0].begin().key(), "bearerAuth");
}

TEST(JsonSchema, SubsetKeywords) {
    const json root = {{"defs", {{"Pos", {{"type", "number"}, {"minimum", 0}}}}}};
    const json s = {{"type", "object"},
                    {"required", {"a"}},
                    {"additionalProperties", false},
                    {"properties",
                     {{"a", {{"$ref", "#/defs/Pos"}}},
                      {"b", {{"type", {"string", "null"}}, {"maxLength", 3}}},
                      {"c", {{"type", "array"}, {"items", {{"enum", {"x", "y"}}}}, {"minItems", 1}}},
                      {"d", {{"type", "string"}, {"format", "date-time"}}},
                      {"e", {{"oneOf", {{{"type", "integer"}}, {{"type", "null"}}}}}},
                      {"f", {{"type", "string"}, {"pattern", "^[a-z]+$"}}}}}};
    EXPECT_TRUE(
        validate_schema(
            root, s,
            {{"a", 1}, {"b", nullptr}, {"c", {"x"}}, {"d", "2024-05-01T06:00:00Z"}, {"e", nullptr}, {"f", "abc"}})
            .empty());
    auto errs = validate_schema(
        root, s,
        {{"a", -1}, {"b", "long"}, {"c", json::array()}, {"d", "2024-05-01"}, {"e", 1.5}, {"f", "ABC"}, {"g", 0}});
    std::set<std::string> ptrs;
    for (const auto& e : errs) ptrs.insert(e.pointer);
    EXPECT_EQ(ptrs, (std::set<std::string>{"/a", "/b", "/c", "/d", "/e", "/f", "/g"}));
    errs = validate_schema(root, s, json::object());
    ASSERT_EQ(errs.size(), 1u);
    EXPECT_EQ(errs[0].pointer, "/a");
    EXPECT_EQ(errs[0].detail, "is required");
    EXPECT_EQ(validate_schema(root, s, json::array()).at(0).detail, "must be object");
}

}  // namespace
}  // namespace feeder::api
