// Mount transforms: device reports to camera poses in the studio, against hand-worked geometry.
#include "tracking/mount.hpp"

#include <cmath>

#include <gtest/gtest.h>

#include "config/reader.hpp"

namespace vset::tracking {
namespace {

void expect_vec(const glm::dvec3& got, const glm::dvec3& want, double tol = 1e-12) {
    EXPECT_NEAR(got.x, want.x, tol);
    EXPECT_NEAR(got.y, want.y, tol);
    EXPECT_NEAR(got.z, want.z, tol);
}

Pose pose(glm::dvec3 p, double pan_deg, double tilt_deg = 0.0, double roll_deg = 0.0) {
    return {p, orientation_from_ptr({deg_to_rad(pan_deg), deg_to_rad(tilt_deg), deg_to_rad(roll_deg)})};
}

TEST(Mount, IdentityLeavesTheReportAlone) {
    const MountTransform m;
    EXPECT_TRUE(m.is_identity());
    const Pose d = pose({1, 2, 3}, 30, -10, 5);
    const Pose c = m.apply(d);
    expect_vec(c.position, d.position);
    EXPECT_NEAR(std::abs(glm::dot(c.orientation, d.orientation)), 1.0, 1e-12);
}

TEST(Mount, APanTiltHeadOnAPedestalYieldsTheCameraPose) {
    // Head base 1.2 m above floor mark (2, -3); the lens's entrance pupil sits 0.1 m ahead of and
    // 0.15 m above the tilt axis. Head panned 90 degrees right: forward is +X, so the pupil is
    // at (2 + 0.1, -3, 1.2 + 0.15) and the camera looks along +X.
    MountTransform m;
    m.base = pose({2.0, -3.0, 1.2}, 0);
    m.camera = pose({0.0, 0.1, 0.15}, 0);
    const Pose c = m.apply(pose({0, 0, 0}, 90));
    expect_vec(c.position, {2.1, -3.0, 1.35});
    expect_vec(c.orientation * glm::dvec3(0, 1, 0), {1, 0, 0});
    // Tilted up 90 degrees instead: the pupil swings to 0.1 m above and 0.15 m behind the axis.
    const Pose up = m.apply(pose({0, 0, 0}, 0, 90));
    expect_vec(up.position, {2.0, -3.0 - 0.15, 1.2 + 0.1});
    expect_vec(up.orientation * glm::dvec3(0, 1, 0), {0, 0, 1});
}

TEST(Mount, ARotatedBaseTurnsTheDevicesWorld) {
    // A tracker whose origin is turned 180 degrees (its forward is the studio's -Y), 5 m ahead.
    MountTransform m;
    m.base = pose({0.0, 5.0, 0.0}, 180);
    const Pose c = m.apply(pose({1.0, 2.0, 1.5}, 0));
    expect_vec(c.position, {-1.0, 3.0, 1.5});
    expect_vec(c.orientation * glm::dvec3(0, 1, 0), {0, -1, 0});
    const PanTiltRoll a = ptr_from_orientation(c.orientation);
    EXPECT_NEAR(std::abs(rad_to_deg(a.pan)), 180.0, 1e-9);  // the wrap: +-180 are the same pan
}

TEST(Mount, ComposeWithTheInverseIsTheIdentity) {
    const Pose p = pose({0.3, -7.0, 2.2}, 123, -45, 17);
    const Pose i = compose(p, inverse(p));
    expect_vec(i.position, {0, 0, 0});
    EXPECT_NEAR(std::abs(i.orientation.w), 1.0, 1e-12);
    // At the tilt singularity too (pan and roll share an axis there).
    const Pose s = pose({1, 1, 1}, 30, 90, 10);
    expect_vec(compose(inverse(s), s).position, {0, 0, 0});
}

TEST(Mount, ReadFromConfig) {
    auto doc = config::Document::parse_string(
        "[mount]\nposition = [2.0, -3.0, 1.2]\nrotation_deg = [90, 0, 0]\ncamera_position = [0, 0.1, 0.15]\n",
        "m.toml");
    auto t = doc->root().table("mount");
    ASSERT_TRUE(t.has_value());
    const MountTransform m = mount_transform_from(*t);
    EXPECT_FALSE(m.is_identity());
    expect_vec(m.base.position, {2.0, -3.0, 1.2});
    expect_vec(m.base.orientation * glm::dvec3(0, 1, 0), {1, 0, 0});
    expect_vec(m.camera.position, {0, 0.1, 0.15});

    auto bad = config::Document::parse_string("[mount]\nposition = [1, 2]\n", "b.toml");
    auto bt = bad->root().table("mount");
    EXPECT_THROW((void)mount_transform_from(*bt), config::ConfigError);
    auto unknown = config::Document::parse_string("[mount]\noffset = [1, 2, 3]\n", "u.toml");
    auto ut = unknown->root().table("mount");
    EXPECT_THROW((void)mount_transform_from(*ut), config::ConfigError);
}

}  // namespace
}  // namespace vset::tracking
