// Human-readable output of the feederctl commands: tables and one-line summaries from the API's JSON.
#include "feeder/ctl/render.hpp"

#include "feeder/ctl/table.hpp"

namespace feeder::ctl {

namespace {

const json& field(const json& obj, const char* key) {
    static const json null;
    if (!obj.is_object()) return null;
    const auto it = obj.find(key);
    return it == obj.end() ? null : *it;
}

std::string indent(const std::string& text, const std::string& by) {
    std::string out;
    std::size_t start = 0;
    while (start < text.size()) {
        const auto end = text.find('\n', start);
        out += by + text.substr(start, end - start) + '\n';
        if (end == std::string::npos) break;
        start = end + 1;
    }
    return out;
}

const json& as_array(const json& v) {
    static const json empty = json::array();
    return v.is_array() ? v : empty;
}

std::string joined_text(const json& v, const char* sep) {
    if (!v.is_array()) return cell(v);
    std::string out;
    for (const auto& e : v) {
        if (!out.empty()) out += sep;
        out += e.is_object() && e.contains("text") ? cell(e["text"]) : cell(e);
    }
    return out;
}

void flatten(const std::string& prefix, const json& v, Table& t) {
    if (v.is_object() && !v.empty()) {
        for (const auto& [k, sub] : v.items()) flatten(prefix.empty() ? k : prefix + "." + k, sub, t);
    } else {
        t.add_row({prefix, cell(v)});
    }
}

}  // namespace

bool dose_is_final(const std::string& status) {
    return status == "delivered" || status == "aborted" || status == "failed" || status == "lost";
}

std::string render_status(const json& farm, const json& ponds, const json& dispensers) {
    std::string out = "farm: " + cell_field(farm, "name");
    if (field(farm, "timezone").is_string()) out += " (" + cell_field(farm, "timezone") + ")";
    out += "\n\n";

    Table p({{"pond"},
             {"name"},
             {"paused"},
             {"do_mg_l", Align::kRight},
             {"temperature_c", Align::kRight},
             {"do_at"},
             {"temperature_at"}});
    for (const auto& pond : as_array(ponds)) {
        const json& cond = field(pond, "conditions");
        p.add_row({cell_field(pond, "id"), cell_field(pond, "name"), cell_field(pond, "paused"),
                   fixed(field(cond, "do_mg_l"), 1), fixed(field(cond, "temperature_c"), 1), cell_field(cond, "do_at"),
                   cell_field(cond, "temperature_at")});
    }
    out += p.empty() ? "no ponds\n" : p.render();
    out += '\n';

    Table d({{"id"}, {"pond"}, {"zone"}, {"online"}, {"mode"}, {"faults"}, {"hopper_g", Align::kRight}, {"dose"}});
    for (const auto& disp : as_array(dispensers)) {
        const json& st = field(disp, "state");
        std::string mode = cell_field(st, "mode");
        // A disabled dispenser keeps its mode but is skipped by the planner: say so where the mode is.
        if (field(disp, "enabled").is_boolean() && !field(disp, "enabled").get<bool>()) mode += " (disabled)";
        std::string dose = "-";
        if (!field(st, "dose_id").is_null()) {
            dose = "#" + cell(field(st, "dose_id"));
            if (!field(st, "dose_state").is_null()) dose += " " + cell(field(st, "dose_state"));
            if (field(st, "progress_pct").is_number()) dose += " " + fixed(field(st, "progress_pct"), 0) + "%";
        }
        d.add_row({cell_field(disp, "id"), cell_field(disp, "pond"), cell_field(disp, "zone"), cell_field(st, "online"),
                   mode, joined(field(st, "faults")), mass(field(st, "hopper_g")), dose});
    }
    out += d.empty() ? "no dispensers\n" : d.render();
    return out;
}

std::string render_plan(const json& plan) {
    std::string out = "plan for pond " + cell_field(plan, "pond") + " on " + cell_field(plan, "date") +
                      ": daily ration " + mass(field(plan, "daily_ration_g")) + " g\n";
    if (const json& f = field(plan, "factors"); f.is_object() && !f.empty()) {
        std::string line;
        for (const auto& [k, v] : f.items()) line += (line.empty() ? "" : ", ") + k + " " + fixed(v, 2);
        out += "factors: " + line + '\n';
    }
    if (const json& r = field(plan, "reasons"); r.is_array() && !r.empty())
        out += "reasons: " + joined_text(r, "; ") + '\n';

    for (const auto& meal : as_array(field(plan, "meals"))) {
        const std::string status = cell_field(meal, "status");
        out += "\nmeal " + cell_field(meal, "meal") + " at " + cell_field(meal, "time") + ": " + status + ", " +
               mass(field(meal, "total_g")) + " g";
        if (!field(meal, "reason").is_null() && cell_field(meal, "reason") != "-")
            out += " — " + cell_field(meal, "reason");
        out += '\n';
        Table z({{"zone"}, {"weight", Align::kRight}, {"mass_g", Align::kRight}});
        for (const auto& zone : as_array(field(meal, "zones")))
            z.add_row({cell_field(zone, "zone"), fixed(field(zone, "weight"), 3), mass(field(zone, "mass_g"))});
        if (!z.empty()) out += indent(z.render(), "  ");
        Table d({{"dispenser"}, {"zone"}, {"mass_g", Align::kRight}, {"doses_g"}});
        for (const auto& disp : as_array(field(meal, "dispensers"))) {
            std::string doses;
            for (const auto& m : as_array(field(disp, "doses"))) doses += (doses.empty() ? "" : " + ") + mass(m);
            d.add_row({cell_field(disp, "dispenser"), cell_field(disp, "zone"), mass(field(disp, "mass_g")),
                       doses.empty() ? "-" : doses});
        }
        if (!d.empty()) {
            if (!z.empty()) out += '\n';
            out += indent(d.render(), "  ");
        }
    }

    const json& refills = as_array(field(plan, "refill_requests"));
    if (!refills.empty()) {
        out += "\nrefill requests\n";
        Table r({{"dispenser"}, {"needed_g", Align::kRight}, {"hopper_g", Align::kRight}, {"before_meal"}});
        for (const auto& q : refills)
            r.add_row({cell_field(q, "dispenser"), mass(field(q, "needed_g")), mass(field(q, "hopper_g")),
                       cell_field(q, "before_meal")});
        out += r.render();
    }
    return out;
}

std::string render_meals(const json& meal_runs) {
    Table t({{"id", Align::kRight},
             {"pond"},
             {"meal"},
             {"date"},
             {"time"},
             {"status"},
             {"planned_g", Align::kRight},
             {"delivered_g", Align::kRight},
             {"doses", Align::kRight},
             {"reason"}});
    for (const auto& m : as_array(meal_runs))
        t.add_row(
            {cell_field(m, "id"), cell_field(m, "pond"), cell_field(m, "meal"), cell_field(m, "date"),
             cell_field(m, "time"), cell_field(m, "status"), mass(field(m, "planned_g")), mass(field(m, "delivered_g")),
             field(m, "doses").is_array() ? std::to_string(field(m, "doses").size()) : "-", cell_field(m, "reason")});
    return t.empty() ? "no meals\n" : t.render();
}

std::string render_doses(const json& doses) {
    Table t({{"id", Align::kRight},
             {"created_at"},
             {"pond"},
             {"zone"},
             {"dispenser"},
             {"meal"},
             {"controller"},
             {"status"},
             {"target_g", Align::kRight},
             {"delivered_g", Align::kRight},
             {"error_g", Align::kRight},
             {"fault"}});
    for (const auto& d : as_array(doses))
        t.add_row({cell_field(d, "id"), cell_field(d, "created_at"), cell_field(d, "pond"), cell_field(d, "zone"),
                   cell_field(d, "dispenser"), cell_field(d, "meal"), cell_field(d, "controller"),
                   cell_field(d, "status"), mass(field(d, "target_g")), mass(field(d, "delivered_g")),
                   mass(field(d, "error_g")), cell_field(d, "fault")});
    return t.empty() ? "no doses\n" : t.render();
}

std::string render_events(const json& events) {
    Table t({{"id", Align::kRight},
             {"at"},
             {"severity"},
             {"kind"},
             {"pond"},
             {"dispenser"},
             {"dose"},
             {"active"},
             {"acked_by"},
             {"text"}});
    for (const auto& e : as_array(events))
        t.add_row({cell_field(e, "id"), cell_field(e, "at"), cell_field(e, "severity"), cell_field(e, "kind"),
                   cell_field(e, "pond"), cell_field(e, "dispenser"), cell_field(e, "dose"), cell_field(e, "active"),
                   cell_field(e, "acked_by"), cell_field(e, "text")});
    return t.empty() ? "no events\n" : t.render();
}

std::string render_health(const json& health) {
    std::string out = "status: " + cell_field(health, "status") + '\n';
    Table t({{"check"}, {"value"}});
    flatten("", field(health, "checks"), t);
    if (field(health, "checks").is_object() && !field(health, "checks").empty()) out += t.render();
    return out;
}

std::string describe_dose(const json& dose) {
    std::string out = "dose " + cell_field(dose, "id") + ": dispenser " + cell_field(dose, "dispenser") + " (pond " +
                      cell_field(dose, "pond") + ", zone " + cell_field(dose, "zone") + "), target " +
                      mass(field(dose, "target_g")) + " g";
    if (!field(dose, "controller").is_null()) out += ", controller " + cell_field(dose, "controller");
    out += ", " + cell_field(dose, "status");
    if (field(dose, "delivered_g").is_number()) {
        out += ", delivered " + mass(field(dose, "delivered_g")) + " g";
        if (field(dose, "error_g").is_number()) out += " (error " + mass(field(dose, "error_g")) + " g)";
    }
    if (!field(dose, "fault").is_null() && cell_field(dose, "fault") != "-")
        out += ", fault " + cell_field(dose, "fault");
    return out + '\n';
}

std::string describe_pond(const json& pond) {
    std::string out = "pond " + cell_field(pond, "id");
    if (field(pond, "name").is_string()) out += " (" + cell_field(pond, "name") + ")";
    const json& paused = field(pond, "paused");
    out += paused.is_boolean() ? (paused.get<bool>() ? ": paused" : ": not paused") : ": paused " + cell(paused);
    return out + '\n';
}

std::string describe_event(const json& e) {
    std::string out = "event " + cell_field(e, "id") + " [" + cell_field(e, "severity") + "] " + cell_field(e, "kind") +
                      ": " + cell_field(e, "text");
    if (!field(e, "acked_by").is_null())
        out += " — acknowledged by " + cell_field(e, "acked_by") + " at " + cell_field(e, "acked_at");
    return out + '\n';
}

std::string describe_observation(const json& o) {
    std::string out = "observation " + cell_field(o, "id") + ": pond " + cell_field(o, "pond");
    if (!field(o, "zone").is_null()) out += " zone " + cell_field(o, "zone");
    out += " " + cell_field(o, "kind") + " = " + cell_field(o, "value");
    if (!field(o, "at").is_null()) out += " at " + cell_field(o, "at");
    return out + '\n';
}

std::string progress_line(const json& dose, const json& dispenser) {
    std::string out = "dose " + cell_field(dose, "id") + ": " + cell_field(dose, "status");
    const json& st = field(dispenser, "state");
    // The dispenser's state may already be on the next dose: use its progress only when it is ours.
    if (!field(st, "dose_id").is_null() && field(st, "dose_id") == field(dose, "id") &&
        field(st, "progress_pct").is_number()) {
        out += " " + fixed(field(st, "progress_pct"), 0) + "%";
        if (field(dose, "target_g").is_number()) out += " of " + mass(field(dose, "target_g")) + " g";
    } else if (field(dose, "delivered_g").is_number()) {
        out += ", " + mass(field(dose, "delivered_g")) + " of " + mass(field(dose, "target_g")) + " g";
    }
    return out + '\n';
}

}  // namespace feeder::ctl
