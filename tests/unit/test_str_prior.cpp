// The paper pipeline's STR prior: the ZOH model of the identified plant, the fixed 8 s of constant effort, the held K.
#include <gtest/gtest.h>

#include <cmath>

#include "feeder/calib/identify.hpp"
#include "feeder/commission/analysis.hpp"
#include "feeder/control.hpp"

namespace feeder {
namespace {

TEST(StrPrior, ZohModelHasItsPolesAtOneAndTheLag) {
    const double k = 12.0, t = 0.4, dt = 0.1;
    const calib::ArxModel m = calib::zoh_arx(k, t, dt);
    const double p = std::exp(-dt / t);
    EXPECT_NEAR(1.0 + m.a1 + m.a2, 0.0, 1e-12) << "Eq. 17: a pole at z = 1";
    EXPECT_NEAR(m.a2, p, 1e-12);
    // the steady ramp: a unit duty adds K dt grams a tick, (b1 + b2) / (1 - p) of the model
    EXPECT_NEAR((m.b1 + m.b2) / (1.0 - p), k * dt, 1e-9);
    EXPECT_THROW(calib::zoh_arx(0.0, t, dt), std::invalid_argument);
    EXPECT_THROW(calib::zoh_arx(k, -1.0, dt), std::invalid_argument);
}

ControllerConfig str_with_prior(const calib::ArxModel& m) {
    ControllerConfig c;
    c.kind = ControllerKind::kStr;
    c.str.init_duty = 0.6f;
    c.str.min_ticks = 80;
    c.str.kmax = 100.0f;
    c.str.p0 = 1.0f;
    c.str.theta0[0] = static_cast<float>(m.a1);
    c.str.theta0[1] = static_cast<float>(m.a2);
    c.str.theta0[2] = static_cast<float>(m.b1);
    c.str.theta0[3] = static_cast<float>(m.b2);
    return c;
}

TEST(StrPrior, ConstantEffortForExactlyMinTicksThenThePriorsKWhenNoEstimateIsValid) {
    const calib::ArxModel m = calib::zoh_arx(12.0, 0.4, 0.1);
    ControllerConfig c = str_with_prior(m);
    c.str.constraint_tol = 1e-9f;  // no estimate of the dose's own passes: the prior's K is what is held
    // the prior's own K passes the same test (its constraint is exact up to float rounding)
    c.str.theta0[1] = -1.0f - c.str.theta0[0];
    DoseController ctl;
    ASSERT_TRUE(ctl.configure(c));
    const float k0 = str_gain(c.str.theta0[0], c.str.theta0[1], c.str.theta0[2], c.str.theta0[3]);
    ASSERT_GT(k0, 0.0f);
    EXPECT_FLOAT_EQ(ctl.gain(), k0) << "a segment starts with the prior's K";
    float mass = 0.0f;
    for (int k = 0; k < 80; ++k) {
        EXPECT_FLOAT_EQ(ctl.step(1000.0f, mass), 0.6f) << "the paper's 8 s of constant effort, tick " << k;
        EXPECT_FALSE(ctl.str_law_running());
        mass += 0.6f * 1.2f;
    }
    const float e = 1000.0f - mass;
    EXPECT_FLOAT_EQ(ctl.step(1000.0f, mass), std::fmin(1.0f, k0 * e));
    EXPECT_TRUE(ctl.str_law_running());
    EXPECT_FALSE(ctl.str_valid()) << "no estimate of its own was valid";
}

TEST(StrPrior, ZeroPriorIsThisProjectsEarlierStr) {
    AppConfig cfg;
    cfg.pipeline = Pipeline::kPaper;
    commission::Identification id;
    id.fit.k_g_s = 12.0;
    id.fit.t_s = 0.4;
    commission::set_str_prior(cfg, id, 10.0f);
    const StrParams& st = cfg.dose.controllers[2].str;
    EXPECT_NEAR(st.theta0[1], std::exp(-0.25), 1e-6);
    EXPECT_EQ(st.p0, 1.0f);
    commission::set_str_zero_prior(cfg);
    for (float t : st.theta0) EXPECT_EQ(t, 0.0f);
    EXPECT_EQ(st.p0, StrParams{}.p0);
    // without a prior there is no K to hold: constant effort until an estimate is valid
    ControllerConfig c;
    c.kind = ControllerKind::kStr;
    c.str = st;
    DoseController ctl;
    ASSERT_TRUE(ctl.configure(c));
    EXPECT_EQ(ctl.gain(), 0.0f);
}

}  // namespace
}  // namespace feeder
