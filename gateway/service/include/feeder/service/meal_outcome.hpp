// How a meal run ended, from its plan and its doses: done, short (with the grams), stopped; the one rule for "short".
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "feeder/store/types.hpp"

namespace feeder::service {

// The rule for "short": a meal whose doses are all final is short when it delivered less than
// planned by more than max(kShortMinG, kShortFraction x planned). 1 g is a few doses' measured
// error (the bench's worst steady estimator error is 0.14 g a dose, a meal is a few doses per
// dispenser); 1 % keeps a large meal's rounding from reading as a shortfall.
constexpr double kShortMinG = 1.0;
constexpr double kShortFraction = 0.01;
double short_tolerance_g(double planned_g);

struct MealOutcome {
    store::MealStatus status = store::MealStatus::kDone;  // done, short or stopped
    std::string reason;                                   // in words, with the grams
    double short_g = 0;                                   // planned - delivered, >= 0
};

// The outcome of a meal run whose doses are all final (nullopt while one is not). A dose that ended
// with fault "stopped" (the units' emergency stop: stop-all, or an operator at the unit) makes the
// meal stopped, whatever it delivered; `stop_reason` ("" when unknown) says who stopped it.
// Otherwise short by the rule above, else done. No doses at all with something planned is short.
std::optional<MealOutcome> meal_outcome(double planned_g, const std::vector<store::DoseRecord>& doses,
                                        const std::string& stop_reason = {});

}  // namespace feeder::service
