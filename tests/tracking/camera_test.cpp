#include "tracking/camera.hpp"

#include <cmath>
#include <numbers>
#include <random>

#include <gtest/gtest.h>
#include <glm/gtc/quaternion.hpp>

namespace vset::tracking {
namespace {

constexpr int kW = 1920;
constexpr int kH = 1080;

glm::dvec3 forward(const glm::dquat& q) {
    return q * glm::dvec3(0, 1, 0);
}

void expect_vec(const glm::dvec3& got, const glm::dvec3& want, double tol = 1e-12) {
    EXPECT_NEAR(got.x, want.x, tol);
    EXPECT_NEAR(got.y, want.y, tol);
    EXPECT_NEAR(got.z, want.z, tol);
}

// Difference of two angles, wrapped into (-pi, pi].
double angle_diff(double a, double b) {
    return std::remainder(a - b, 2.0 * std::numbers::pi);
}

TEST(Camera, PanZeroLooksAlongPlusY) {
    const glm::dquat q = orientation_from_ptr({});
    expect_vec(forward(q), glm::dvec3(0, 1, 0));
    expect_vec(q * glm::dvec3(1, 0, 0), glm::dvec3(1, 0, 0));
    expect_vec(q * glm::dvec3(0, 0, 1), glm::dvec3(0, 0, 1));
    const Intrinsics k = Intrinsics::from_hfov(deg_to_rad(50.0), kW, kH);
    const auto p = project_direction(k, q, glm::dvec3(0, 1, 0));
    ASSERT_TRUE(p);
    EXPECT_NEAR(p->x, kW / 2.0, 1e-9);
    EXPECT_NEAR(p->y, kH / 2.0, 1e-9);
}

TEST(Camera, PositivePanTurnsRight) {
    const glm::dquat q = orientation_from_ptr({deg_to_rad(90.0), 0.0, 0.0});
    expect_vec(forward(q), glm::dvec3(1, 0, 0));
    const Intrinsics k = Intrinsics::from_hfov(deg_to_rad(50.0), kW, kH);
    const auto p = project_direction(k, q, glm::dvec3(1, 0, 0));
    ASSERT_TRUE(p);
    EXPECT_NEAR(p->x, kW / 2.0, 1e-9);
    EXPECT_NEAR(p->y, kH / 2.0, 1e-9);
    // The old forward (+Y) is now to the camera's left, behind its image plane.
    EXPECT_FALSE(project_direction(k, q, glm::dvec3(-1, 0, 0)));
    // A small pan to the right moves a fixed world point left in the image.
    const glm::dquat small = orientation_from_ptr({deg_to_rad(5.0), 0.0, 0.0});
    EXPECT_LT(project_direction(k, small, glm::dvec3(0, 1, 0))->x, kW / 2.0);
}

TEST(Camera, PositiveTiltLooksUp) {
    const glm::dquat q = orientation_from_ptr({0.0, deg_to_rad(30.0), 0.0});
    expect_vec(forward(q), glm::dvec3(0, std::cos(deg_to_rad(30.0)), std::sin(deg_to_rad(30.0))));
    const Intrinsics k = Intrinsics::from_hfov(deg_to_rad(50.0), kW, kH);
    // With the camera level, a direction above the horizon is above the image centre (v smaller).
    const auto p = project_direction(k, orientation_from_ptr({}), glm::dvec3(0, 1, 0.2));
    ASSERT_TRUE(p);
    EXPECT_LT(p->y, kH / 2.0);
    EXPECT_NEAR(p->x, kW / 2.0, 1e-9);
}

TEST(Camera, PositiveRollIsClockwiseSeenFromBehind) {
    const double roll = deg_to_rad(10.0);
    const glm::dquat q = orientation_from_ptr({0.0, 0.0, roll});
    // The camera's top swings to the right (+X) seen from behind, its right side dips.
    expect_vec(q * glm::dvec3(0, 0, 1), glm::dvec3(std::sin(roll), 0, std::cos(roll)));
    expect_vec(q * glm::dvec3(1, 0, 0), glm::dvec3(std::cos(roll), 0, -std::sin(roll)));
    // So the picture turns the other way: world "up" appears rotated counter-clockwise by roll.
    const Intrinsics k = Intrinsics::from_hfov(deg_to_rad(50.0), kW, kH);
    const auto p = project_direction(k, q, glm::dvec3(0, 1, 0.1));
    ASSERT_TRUE(p);
    const double du = (p->x - k.cx) / k.fx;
    const double dv_up = (k.cy - p->y) / k.fy;
    EXPECT_LT(du, 0.0);
    EXPECT_NEAR(std::atan2(-du, dv_up), roll, 1e-12);
}

TEST(Camera, ComposesPanTiltRollAsZXY) {
    const PanTiltRoll a{deg_to_rad(30.0), deg_to_rad(20.0), deg_to_rad(-10.0)};
    const glm::dquat q = orientation_from_ptr(a);
    const glm::dvec3 f = forward(q);
    // Forward depends on pan and tilt only: (sin p cos t, cos p cos t, sin t).
    expect_vec(f, glm::dvec3(std::sin(a.pan) * std::cos(a.tilt), std::cos(a.pan) * std::cos(a.tilt), std::sin(a.tilt)));
}

TEST(Camera, PtrRoundTripOverGridIncludingTheZenith) {
    const double tilts[] = {-90.0, -89.999, -60.0, -30.0, -1.0, 0.0, 1.0, 30.0, 60.0, 89.999, 90.0};
    for (double pan = -180.0; pan <= 180.0; pan += 22.5) {
        for (const double tilt : tilts) {
            for (double roll = -180.0; roll <= 180.0; roll += 30.0) {
                const PanTiltRoll in{deg_to_rad(pan), deg_to_rad(tilt), deg_to_rad(roll)};
                const glm::dquat q = orientation_from_ptr(in);
                const PanTiltRoll out = ptr_from_orientation(q);
                ASSERT_TRUE(std::isfinite(out.pan) && std::isfinite(out.tilt) && std::isfinite(out.roll))
                    << pan << " " << tilt << " " << roll;
                // The recovered angles always rebuild the same orientation.
                const glm::dquat back = orientation_from_ptr(out);
                EXPECT_LT(std::min(glm::length(back - q), glm::length(back + q)), 1e-9)
                    << pan << " " << tilt << " " << roll;
                EXPECT_NEAR(out.tilt, in.tilt, 1e-9);
                if (std::abs(tilt) < 90.0) {
                    // Away from the singularity the angles themselves come back.
                    EXPECT_NEAR(angle_diff(out.pan, in.pan), 0.0, 1e-8) << pan << " " << tilt << " " << roll;
                    EXPECT_NEAR(angle_diff(out.roll, in.roll), 0.0, 1e-8) << pan << " " << tilt << " " << roll;
                } else {
                    EXPECT_EQ(out.roll, 0.0);
                }
            }
        }
    }
}

TEST(Camera, ProjectAndRayAreInverse) {
    std::mt19937_64 rng(99);
    std::uniform_real_distribution<double> ang(-std::numbers::pi, std::numbers::pi);
    std::uniform_real_distribution<double> tilt(-1.5, 1.5);
    std::uniform_real_distribution<double> px(0.0, 1.0);
    for (const double aspect : {1.0, 0.9, 1.2121}) {
        const Intrinsics k = Intrinsics::from_hfov(deg_to_rad(40.0), 720, 486, aspect);
        for (int i = 0; i < 500; ++i) {
            const glm::dquat q = orientation_from_ptr({ang(rng), tilt(rng), ang(rng)});
            const double u = px(rng) * 720.0;
            const double v = px(rng) * 486.0;
            const glm::dvec3 ray = ray_direction(k, q, u, v);
            EXPECT_NEAR(glm::length(ray), 1.0, 1e-12);
            const auto p = project_direction(k, q, ray);
            ASSERT_TRUE(p);
            EXPECT_NEAR(p->x, u, 1e-9);
            EXPECT_NEAR(p->y, v, 1e-9);
            // And a point along the ray from a camera position projects to the same pixel.
            const Pose pose{glm::dvec3(1.0, -3.0, 1.6), q};
            const auto pp = project_point(k, pose, pose.position + ray * 7.5);
            ASSERT_TRUE(pp);
            EXPECT_NEAR(pp->x, u, 1e-9);
            EXPECT_NEAR(pp->y, v, 1e-9);
            EXPECT_FALSE(project_point(k, pose, pose.position - ray * 7.5));
        }
    }
}

TEST(Camera, FieldOfViewSpansTheRaster) {
    const Intrinsics k = Intrinsics::from_hfov(deg_to_rad(60.0), kW, kH);
    const glm::dquat q = orientation_from_ptr({});
    // The ray through the left raster edge is 30 degrees left of forward.
    const glm::dvec3 left = ray_direction(k, q, 0.0, kH / 2.0);
    EXPECT_NEAR(std::atan2(left.x, left.y), -deg_to_rad(30.0), 1e-12);
}

}  // namespace
}  // namespace vset::tracking
