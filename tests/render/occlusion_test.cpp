// The occlusion pass against independent per-pixel ray computations: the ray-traced set's depth
// (a desk in front of the talent, a pillar behind), the scene's occluder quads (in front, behind,
// straddling the talent's plane), and the hard cases (edge-on, a camera inside the talent or
// looking away, no depth, NaN depth).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "config/reader.hpp"
#include "gltf_builder.hpp"
#include "render/compositor.hpp"
#include "render/gltf_background.hpp"
#include "render/gltf_set.hpp"
#include "render/occlusion.hpp"
#include "render/pipeline.hpp"
#include "render/scene.hpp"
#include "render/settings.hpp"
#include "view_helpers.hpp"

namespace vset::render {
namespace {

using testing::GltfBuilder;
using testing::look_at;
using testing::test_format;
using tracking::CameraState;

constexpr float kInf = std::numeric_limits<float>::infinity();

// One field of keyed rows: foreground 0.5 (premultiplied), alpha 1, a screen shadow 0.25.
struct Field {
    Field(const VideoFormat& f, bool with_shadow)
        : width(f.width),
          rows(f.field_height()),
          planes(static_cast<std::size_t>(8 * f.width * rows), 0.f),
          depth(rows, width, CV_32FC1, cv::Scalar(kInf)),
          shadow(with_shadow) {
        for (int r = 0; r < rows; ++r) {
            for (int x = 0; x < width; ++x) {
                for (int p = 0; p < 3; ++p) {
                    at(p, r, x) = 0.5f;
                }
                at(3, r, x) = 1.f;
                at(7, r, x) = 0.25f;
            }
        }
    }
    float& at(int plane, int r, int x) { return planes[static_cast<std::size_t>((r * 8 + plane) * width + x)]; }
    KeyedRow row(int r, bool with_depth) {
        float* p = &at(0, r, 0);
        KeyedRow k{r, width, p, p + width, p + 2 * width, p + 3 * width, p + 4 * width, p + 5 * width, p + 6 * width};
        k.shadow = shadow ? p + 7 * width : nullptr;
        k.set_depth = with_depth ? depth.ptr<float>(r) : nullptr;
        return k;
    }
    void run(OcclusionPass& pass, const CameraState& cam, int parity, bool with_depth) {
        pass.begin_field(cam, parity, PreviousField{cv::Mat(), cv::Mat(), 0});
        for (int r = 0; r < rows; ++r) {
            pass.run(row(r, with_depth));
        }
    }
    cv::Mat alpha() {
        cv::Mat a(rows, width, CV_32FC1);
        for (int r = 0; r < rows; ++r) {
            for (int x = 0; x < width; ++x) {
                a.at<float>(r, x) = at(3, r, x);
            }
        }
        return a;
    }
    int width;
    int rows;
    std::vector<float> planes;
    cv::Mat depth;
    bool shadow;
};

std::string temp_path(const std::string& name) {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    const auto dir = std::filesystem::temp_directory_path() / ("vset_occlusion_" + std::string(info->name()));
    std::filesystem::create_directories(dir);
    return (dir / name).string();
}

OcclusionSettings hard(double bias = 0.15) {
    OcclusionSettings s;
    s.bias_m = bias;
    s.feather_m = 0.0;
    s.feather_px = 0.0;
    return s;
}

ScreenQuad quad(glm::dvec3 a, glm::dvec3 b, glm::dvec3 c, glm::dvec3 d) {
    return {{a, b, c, d}};
}

// The ray of field pixel (x, r)'s centre, written here on its own.
glm::dvec3 pixel_ray(const VideoFormat& f, const CameraState& cam, int parity, int x, int r) {
    return tracking::ray_direction(test::intrinsics(f, cam), cam.pose.orientation, x + 0.5,
                                   test::frame_v(f, parity, r + 0.5));
}
double forward_of(const CameraState& cam, const glm::dvec3& d) {
    return glm::dot(d, glm::normalize(cam.pose.orientation) * glm::dvec3(0.0, 1.0, 0.0));
}
// The talent's plane: through (talent.position, 0), normal horizontal towards the eye. Depth along
// the optical axis; +inf where the ray does not meet it in front.
double talent_depth(const TalentSettings& t, const CameraState& cam, const glm::dvec3& d) {
    const glm::dvec3 base(t.position, 0.0);
    glm::dvec3 n = cam.pose.position - base;
    n.z = 0.0;
    n = glm::normalize(n);
    const double across = glm::dot(n, d);
    if (!(across < 0.0)) {
        return std::numeric_limits<double>::infinity();
    }
    return glm::dot(n, base - cam.pose.position) / across * forward_of(cam, d);
}
// Slab test: distance along the unit ray to an axis-aligned box (inf: missed), and how far inside
// the box's silhouette the ray passes (the slab overlap), to skip rays grazing an edge.
double box_distance(const glm::dvec3& eye, const glm::dvec3& d, const glm::dvec3& lo, const glm::dvec3& hi,
                    double& overlap) {
    double t0 = 0.0, t1 = std::numeric_limits<double>::infinity();
    for (int a = 0; a < 3; ++a) {
        const double inv = 1.0 / d[a];
        double ta = (lo[a] - eye[a]) * inv, tb = (hi[a] - eye[a]) * inv;
        if (ta > tb) {
            std::swap(ta, tb);
        }
        t0 = std::max(t0, ta);
        t1 = std::min(t1, tb);
    }
    overlap = t1 - t0;
    return t0 < t1 ? t0 : std::numeric_limits<double>::infinity();
}

TEST(Occlusion, TheRayTracedDeskHidesExactlyThePixelsWhereItIsNearerThanThePolygon) {
    // A desk between the camera and the talent hides its legs; a pillar behind it hides nothing;
    // the floor in front of the talent's plane hides what the keyer kept below the feet.
    const glm::dvec3 desk_lo(-0.5, 2.4, 0.0), desk_hi(0.3, 2.9, 0.9);
    const glm::dvec3 pillar_lo(0.4, 4.5, 0.0), pillar_hi(0.9, 5.0, 2.5);
    GltfBuilder b;
    const int grey = b.material({0.5, 0.5, 0.5});
    b.mesh_node(b.floor(30.0, grey));
    b.mesh_node(b.box(desk_lo, desk_hi, grey));
    b.mesh_node(b.box(pillar_lo, pillar_hi, grey));
    const std::string path = temp_path("set.gltf");
    b.write_gltf(path);
    GltfRenderSettings rs;
    rs.light_samples = 1;
    const GltfSet set(load_gltf(path), rs);
    const VideoFormat f = test_format(160, 120, true);
    const CameraState cam = look_at({0.4, -1.0, 1.6}, {0.1, 3.5, 0.9}, 0.9);
    TalentSettings talent;  // at (0, 3.5)
    for (const int parity : {0, 1}) {
        Field field(f, true);
        cv::Mat picture;
        set.render_planar(cam, f, parity, picture, &field.depth);
        OcclusionPass pass(hard(), talent, f, true);
        EXPECT_TRUE(pass.wants_set_depth());
        field.run(pass, cam, parity, true);
        int hidden = 0, shown_on_desk = 0, behind_pillar = 0, judged = 0;
        for (int r = 0; r < field.rows; ++r) {
            for (int x = 0; x < field.width; ++x) {
                const glm::dvec3 d = pixel_ray(f, cam, parity, x, r);
                double desk_overlap = 0.0, pillar_overlap = 0.0;
                const double desk = box_distance(cam.pose.position, d, desk_lo, desk_hi, desk_overlap);
                const double pillar = box_distance(cam.pose.position, d, pillar_lo, pillar_hi, pillar_overlap);
                const double floor = d.z < 0.0 ? -cam.pose.position.z / d.z : std::numeric_limits<double>::infinity();
                const double nearest = std::min({desk, pillar, floor}) * forward_of(cam, d);
                const double poly = talent_depth(talent, cam, d);
                // Rays grazing a box edge, or whose nearest surface is within 1 mm of the talent's
                // front, are not judged (the set's float depth may fall either side).
                if (std::abs(desk_overlap) < 1e-3 || std::abs(pillar_overlap) < 1e-3 ||
                    std::abs(nearest - (poly - 0.15)) < 1e-3) {
                    continue;
                }
                ++judged;
                const bool expect_hidden = std::isfinite(poly) && nearest < poly - 0.15;
                const float a = field.at(3, r, x);
                ASSERT_EQ(a, expect_hidden ? 0.f : 1.f) << "parity " << parity << " pixel " << x << "," << r;
                EXPECT_EQ(field.at(0, r, x), expect_hidden ? 0.f : 0.5f);
                EXPECT_EQ(field.at(7, r, x), expect_hidden ? 0.f : 0.25f);  // the screen shadow too
                hidden += expect_hidden ? 1 : 0;
                shown_on_desk += !expect_hidden && std::isfinite(desk) ? 1 : 0;
                behind_pillar += !expect_hidden && std::isfinite(pillar) && pillar < floor ? 1 : 0;
            }
        }
        EXPECT_GT(judged, field.rows * field.width * 9 / 10);
        EXPECT_GT(hidden, 500);         // the desk and the floor below the feet
        EXPECT_GT(behind_pillar, 200);  // the pillar is behind: the talent shows over it
        EXPECT_EQ(shown_on_desk, 0);    // the desk is in front wherever it shows
        EXPECT_EQ(pass.stats().edge_on, 0u);
    }
}

TEST(Occlusion, TheCompositorGivesThePassTheTracedDepthAndTheSetShowsWhereTheTalentIsHidden) {
    // The whole field path: a grey live field (opaque to the default keyer) over a ray-traced desk
    // in front of the talent. Where the depth test hides the talent the composited matte is 0;
    // elsewhere it is the matte of the same pass that hides nothing (bias 10 m).
    GltfBuilder b;
    const int grey = b.material({0.5, 0.5, 0.5});
    b.mesh_node(b.box({-0.5, 2.4, 0.0}, {0.3, 2.9, 0.9}, grey));
    const std::string path = temp_path("set.gltf");
    b.write_gltf(path);
    GltfRenderSettings rs;
    rs.light_samples = 1;
    const VideoFormat f = test_format(64, 48, true);
    const CameraState cam = look_at({0.4, -1.0, 1.6}, {0.1, 3.5, 0.9}, 0.9);
    TalentSettings talent;
    const VideoField live = testing::grey_live_field(f, 0);
    cv::Mat mattes[2], depth;
    for (const int i : {0, 1}) {
        auto set = std::make_unique<GltfSet>(load_gltf(path), rs);
        cv::Mat picture;
        set->render_planar(cam, f, 0, picture, &depth);
        RowPasses passes;
        passes.push_back(std::make_unique<OcclusionPass>(hard(i == 0 ? 0.15 : 10.0), talent, f, true));
        FieldCompositor comp(default_render_settings(), f, std::make_unique<GltfBackground>(std::move(set), 0),
                             std::move(passes));
        VideoField out;
        comp.process(live, cam, out, mattes[i]);
    }
    int hidden = 0;
    for (int r = 0; r < depth.rows; ++r) {
        for (int x = 0; x < depth.cols; ++x) {
            const double poly = talent_depth(talent, cam, pixel_ray(f, cam, 0, x, r));
            if (depth.at<float>(r, x) < poly - 0.15) {
                ASSERT_EQ(mattes[0].at<std::uint8_t>(r, x), 0) << x << "," << r;
                ++hidden;
            } else {
                ASSERT_EQ(mattes[0].at<std::uint8_t>(r, x), mattes[1].at<std::uint8_t>(r, x)) << x << "," << r;
            }
        }
    }
    EXPECT_GT(hidden, 100);
    EXPECT_GT(cv::countNonZero(mattes[1] == 255), depth.rows * depth.cols * 9 / 10);
}

TEST(Occlusion, TheDepthFeatherRampsLinearlyPastTheBias) {
    // A synthetic set: depth planes at known distances in front of the talent's plane.
    const VideoFormat f = test_format(64, 48, false);
    const CameraState cam = look_at({0.0, -1.0, 1.0}, {0.0, 3.5, 1.0}, 0.8);  // level, facing the polygon
    TalentSettings talent;
    OcclusionSettings s = hard(0.1);
    s.feather_m = 0.2;
    Field field(f, false);
    // The polygon is 4.5 m deep everywhere (a fronto-parallel plane); column x's set at 4.5 - gap.
    std::vector<double> gaps;
    for (int x = 0; x < f.width; ++x) {
        gaps.push_back(-0.1 + 0.5 * x / (f.width - 1));
    }
    for (int r = 0; r < field.rows; ++r) {
        for (int x = 0; x < f.width; ++x) {
            field.depth.at<float>(r, x) = static_cast<float>(4.5 - gaps[static_cast<std::size_t>(x)]);
        }
    }
    OcclusionPass pass(s, talent, f, true);
    field.run(pass, cam, 0, true);
    for (int x = 0; x < f.width; ++x) {
        const double beyond = gaps[static_cast<std::size_t>(x)] - 0.1;  // past the bias
        const double expected = std::clamp(1.0 - beyond / 0.2, 0.0, 1.0);
        EXPECT_NEAR(field.at(3, 10, x), expected, 1e-4) << x;
        EXPECT_NEAR(field.at(0, 30, x), 0.5 * expected, 1e-4) << x;
    }
}

TEST(Occlusion, OccluderQuadsInFrontHideAndBehindDoNot) {
    const VideoFormat f = test_format(128, 96, true);
    const CameraState cam = look_at({0.5, -1.5, 1.7}, {0.0, 3.5, 1.0}, 0.9);
    TalentSettings talent;
    // In front (a desk's face at y = 2.5), behind (a flat at y = 5), and a side flat straddling
    // the talent's plane (x = -0.8, from y = 2 to 5): only its part in front hides.
    const ScreenQuad front = quad({-0.6, 2.5, 0.0}, {0.6, 2.5, 0.0}, {0.6, 2.5, 0.9}, {-0.6, 2.5, 0.9});
    const ScreenQuad behind = quad({-1.0, 5.0, 0.0}, {1.0, 5.0, 0.0}, {1.0, 5.0, 2.5}, {-1.0, 5.0, 2.5});
    const ScreenQuad side = quad({-0.8, 2.0, 0.0}, {-0.8, 5.0, 0.0}, {-0.8, 5.0, 2.0}, {-0.8, 2.0, 2.0});
    {
        OcclusionSettings s = hard();
        s.occluders = {behind};
        Field field(f, false);
        OcclusionPass pass(s, talent, f, false);
        EXPECT_FALSE(pass.wants_set_depth());
        field.run(pass, cam, 1, false);
        EXPECT_EQ(cv::countNonZero(field.alpha() != 1.f), 0);
        EXPECT_EQ(cv::countNonZero(pass.occluder_matte() != 255), 0);
    }
    for (const auto& quads : {std::vector<ScreenQuad>{front}, std::vector<ScreenQuad>{side},
                              std::vector<ScreenQuad>{front, behind, side}}) {
        OcclusionSettings s = hard();
        s.occluders = quads;
        for (const int parity : {0, 1}) {
            Field field(f, false);
            OcclusionPass pass(s, talent, f, false);
            field.run(pass, cam, parity, false);
            int hidden = 0, shown = 0, shown_on_quad = 0;
            for (int r = 0; r < field.rows; ++r) {
                for (int x = 0; x < field.width; ++x) {
                    const glm::dvec3 d = pixel_ray(f, cam, parity, x, r);
                    const double poly = talent_depth(talent, cam, d);
                    double nearest = std::numeric_limits<double>::infinity();
                    bool near_edge = false;
                    for (const ScreenQuad& q : quads) {
                        // The quad's plane along the ray, and whether the hit is inside it by 2 mm.
                        const glm::dvec3 n =
                            glm::normalize(glm::cross(q.corners[1] - q.corners[0], q.corners[3] - q.corners[0]));
                        const double t = glm::dot(n, q.corners[0] - cam.pose.position) / glm::dot(n, d);
                        if (!(t > 0.0)) {
                            continue;
                        }
                        const glm::dvec3 p = cam.pose.position + t * d;
                        double inside = std::numeric_limits<double>::infinity();
                        for (std::size_t i = 0; i < 4; ++i) {
                            const glm::dvec3 e = glm::normalize(q.corners[(i + 1) % 4] - q.corners[i]);
                            inside = std::min(inside, glm::dot(glm::cross(e, p - q.corners[i]), n));
                        }
                        near_edge = near_edge || std::abs(inside) < 2e-3;
                        if (inside > 0.0) {
                            nearest = std::min(nearest, t * forward_of(cam, d));
                        }
                    }
                    if (near_edge || std::abs(nearest - (poly - 0.15)) < 1e-3) {
                        continue;
                    }
                    const bool expect_hidden = std::isfinite(poly) && nearest < poly - 0.15;
                    ASSERT_EQ(field.at(3, r, x), expect_hidden ? 0.f : 1.f) << x << "," << r;
                    hidden += expect_hidden ? 1 : 0;
                    shown += expect_hidden ? 0 : 1;
                    shown_on_quad += !expect_hidden && std::isfinite(nearest) ? 1 : 0;
                }
            }
            EXPECT_GT(hidden, 300);
            EXPECT_GT(shown, 300);
            // The desk's face is in front wherever it is seen; the side flat's far part is behind.
            if (quads.size() == 1 && quads[0].corners[0] == front.corners[0]) {
                EXPECT_EQ(shown_on_quad, 0);
            } else {
                EXPECT_GT(shown_on_quad, 100);
            }
            // The library's reference agrees at the pixel centres.
            const cv::Mat reference = reference_visibility(s, quads, talent, f, cam, parity, 1);
            cv::Mat diff;
            cv::absdiff(reference, field.alpha(), diff);
            EXPECT_LE(cv::countNonZero(diff > 0.5f), 4);
        }
    }
}

TEST(Occlusion, ThePixelFeatherSoftensOnlyTheOccludersEdges) {
    const VideoFormat f = test_format(128, 96, false);
    const CameraState cam = look_at({0.5, -1.5, 1.7}, {0.0, 3.5, 1.0}, 0.9);
    TalentSettings talent;
    OcclusionSettings s = hard();
    s.occluders = {quad({-0.6, 2.5, 0.0}, {0.6, 2.5, 0.0}, {0.6, 2.5, 0.9}, {-0.6, 2.5, 0.9})};
    OcclusionPass sharp(s, talent, f, false);
    s.feather_px = 2.0;
    OcclusionPass soft(s, talent, f, false);
    const PreviousField none{cv::Mat(), cv::Mat(), 0};
    sharp.begin_field(cam, 0, none);
    soft.begin_field(cam, 0, none);
    const cv::Mat& h = sharp.occluder_matte();
    const cv::Mat& m = soft.occluder_matte();
    // Pixels more than 4 sigma + 2 from the hard edge keep their value; within, some are between.
    cv::Mat inside_dist, outside_dist;
    cv::distanceTransform(h, outside_dist, cv::DIST_L2, 5);
    cv::distanceTransform(cv::Mat(255 - h), inside_dist, cv::DIST_L2, 5);
    int between = 0, far = 0;
    for (int r = 0; r < h.rows; ++r) {
        for (int x = 0; x < h.cols; ++x) {
            const float dist = std::max(inside_dist.at<float>(r, x), outside_dist.at<float>(r, x));
            if (dist > 10.f) {
                ASSERT_EQ(m.at<std::uint8_t>(r, x), h.at<std::uint8_t>(r, x)) << x << "," << r;
                ++far;
            }
            between += m.at<std::uint8_t>(r, x) > 0 && m.at<std::uint8_t>(r, x) < 255 ? 1 : 0;
        }
    }
    EXPECT_GT(far, h.rows * h.cols / 2);
    EXPECT_GT(between, 100);
    EXPECT_GT(cv::countNonZero(h == 0), 500);
    // The matte is reset between fields: a camera that no longer sees the occluder hides nothing.
    soft.begin_field(look_at({0.5, -1.5, 1.7}, {0.0, 3.5, 4.0}, 0.3), 0, none);
    EXPECT_EQ(cv::countNonZero(soft.occluder_matte() != 255), 0);
}

TEST(Occlusion, AnEdgeOnPolygonOrAnUnusableCameraLeavesTheKeyAloneAndIsCounted) {
    const VideoFormat f = test_format(48, 32, false);
    TalentSettings talent;
    OcclusionSettings s = hard();
    s.occluders = {quad({-5.0, -5.0, 0.5}, {5.0, -5.0, 0.5}, {5.0, 5.0, 0.5}, {-5.0, 5.0, 0.5})};
    OcclusionPass pass(s, talent, f, true);
    Field field(f, true);
    field.depth.setTo(0.3f);  // the set everywhere nearer than anything
    // Straight above the talent's position, looking down: the polygon has no facing.
    CameraState above = look_at({0.0, 3.5, 5.0}, {0.0, 3.5001, 0.0}, 0.8);
    above.pose.position = {0.0, 3.5, 5.0};
    field.run(pass, above, 0, true);
    EXPECT_EQ(cv::countNonZero(field.alpha() != 1.f), 0);
    EXPECT_EQ(pass.stats().edge_on, 1u);
    CameraState broken = look_at({0.0, -1.0, 1.6}, {0.0, 3.5, 1.0}, 0.8);
    broken.hfov = std::numeric_limits<double>::quiet_NaN();
    field.run(pass, broken, 0, true);
    EXPECT_EQ(cv::countNonZero(field.alpha() != 1.f), 0);
    EXPECT_EQ(pass.stats().unusable_camera, 1u);
    EXPECT_EQ(pass.stats().fields, 2u);
}

TEST(Occlusion, ACameraInsideTheTalentOrLookingAwayHidesNothing) {
    const VideoFormat f = test_format(48, 32, false);
    TalentSettings talent;
    OcclusionSettings s = hard();
    s.occluders = {quad({-2.0, 0.0, 0.0}, {2.0, 0.0, 0.0}, {2.0, 0.0, 3.0}, {-2.0, 0.0, 3.0})};
    // 5 cm from the talent's plane, inside its front (bias 15 cm): the set at 3 cm is not in front.
    {
        OcclusionPass pass(s, talent, f, true);
        Field field(f, true);
        field.depth.setTo(0.03f);
        field.run(pass, look_at({0.0, 3.45, 1.5}, {0.0, 5.0, 1.5}, 0.8), 0, true);
        EXPECT_EQ(cv::countNonZero(field.alpha() != 1.f), 0);
        EXPECT_EQ(pass.stats().edge_on, 0u);
    }
    // Looking away from the talent (it is behind the camera) at an occluder 1 m ahead and a set
    // 1 m away: the view rays do not meet the talent's plane, the key is the key.
    {
        OcclusionPass pass(s, talent, f, true);
        Field field(f, true);
        field.depth.setTo(1.0f);
        field.run(pass, look_at({0.0, 1.0, 1.5}, {0.0, -2.0, 1.5}, 0.8), 0, true);
        EXPECT_EQ(cv::countNonZero(field.alpha() != 1.f), 0);
        EXPECT_EQ(cv::countNonZero(pass.occluder_matte() != 255), 0);
    }
}

TEST(Occlusion, NoSetDepthOrNanDepthLeavesTheKeyBitIdentical) {
    const VideoFormat f = test_format(64, 48, true);
    const CameraState cam = look_at({0.4, -1.0, 1.6}, {0.1, 3.5, 0.9}, 0.9);
    TalentSettings talent;
    OcclusionSettings s;  // the defaults: feathered
    const Field untouched(f, true);
    // +inf everywhere (a picture at infinity) and NaN everywhere: nothing hidden, bit for bit.
    for (const float z : {kInf, std::numeric_limits<float>::quiet_NaN(), -1.f, 0.f}) {
        OcclusionPass pass(s, talent, f, true);
        Field field(f, true);
        field.depth.setTo(z);
        field.run(pass, cam, 1, true);
        EXPECT_EQ(field.planes, untouched.planes) << z;
    }
    // NaN among real depths: the NaN pixels are left alone, the near ones hidden.
    OcclusionPass pass(s, talent, f, true);
    Field field(f, true);
    for (int r = 0; r < field.rows; ++r) {
        for (int x = 0; x < field.width; ++x) {
            field.depth.at<float>(r, x) = x % 2 == 0 ? std::numeric_limits<float>::quiet_NaN() : 1.0f;
        }
    }
    field.run(pass, cam, 1, true);
    for (int r = 0; r < field.rows; ++r) {
        for (int x = 0; x < field.width; ++x) {
            ASSERT_EQ(field.at(3, r, x), x % 2 == 0 ? 1.f : 0.f) << x << "," << r;
        }
    }
    // A pass that asks for depth but is given none (a compositor without it) changes nothing.
    OcclusionPass without(s, talent, f, true);
    Field plain(f, true);
    plain.run(without, cam, 1, false);
    EXPECT_EQ(plain.planes, untouched.planes);
}

TEST(Occlusion, BadSettingsAreRefused) {
    const VideoFormat f = test_format(48, 32, false);
    TalentSettings talent;
    EXPECT_THROW(OcclusionPass(OcclusionSettings{}, talent, f, false), std::invalid_argument);  // nothing to test
    OcclusionSettings s;
    s.bias_m = std::numeric_limits<double>::quiet_NaN();
    EXPECT_THROW(OcclusionPass(s, talent, f, true), std::invalid_argument);
    s = OcclusionSettings{};
    s.feather_px = 40.0;
    EXPECT_THROW(OcclusionPass(s, talent, f, true), std::invalid_argument);
    s = OcclusionSettings{};
    s.occluders = {quad({0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {3, 0, 0})};
    EXPECT_THROW(OcclusionPass(s, talent, f, true), std::invalid_argument);
    EXPECT_THROW(OcclusionPass(OcclusionSettings{}, talent, test_format(0, 0, false), true), std::invalid_argument);
}

Scene parse(const std::string& text) {
    const auto doc = config::Document::parse_string(text, "scene.toml");
    config::Table root = doc->root();
    return scene_from(root, "/scenes", "test");
}

TEST(Occlusion, TheSceneTableIsReadAndASceneWithoutItBuildsNoPass) {
    const VideoFormat f = test_format(64, 36, false);
    const std::string quads =
        "[[occlusion.occluder]]\na = [-1, 2.5, 0]\nb = [1, 2.5, 0]\nc = [1, 2.5, 0.9]\nd = [-1, 2.5, 0.9]\n";
    const Scene s = parse(
        "[scene]\neffects = [\"shadow\", \"occlusion\", \"garbage_matte\"]\n"
        "[shadow]\nlight_direction = [0, 0, -1]\n"
        "[garbage_matte]\n[[garbage_matte.screen]]\na = [-3, 6, 0]\nb = [3, 6, 0]\nc = [3, 6, 3]\n"
        "d = [-3, 6, 3]\n[occlusion]\nbias_m = 0.2\nfeather_m = 0.1\nfeather_px = 2.5\n" +
        quads);
    EXPECT_DOUBLE_EQ(s.occlusion.bias_m, 0.2);
    EXPECT_DOUBLE_EQ(s.occlusion.feather_m, 0.1);
    EXPECT_DOUBLE_EQ(s.occlusion.feather_px, 2.5);
    ASSERT_EQ(s.occlusion.occluders.size(), 1u);
    const RowPasses passes = build_row_passes(s, f);
    ASSERT_EQ(passes.size(), 3u);
    EXPECT_EQ(passes[0]->name(), "garbage_matte");
    EXPECT_EQ(passes[1]->name(), "occlusion");
    EXPECT_EQ(passes[2]->name(), "shadow");
    EXPECT_FALSE(passes[1]->wants_set_depth());  // a panorama has no depth
    // Without the effect: no such pass, even with the table.
    for (const auto& pass : build_row_passes(parse("[scene]\neffects = [\"reflection\"]\n" + quads), f)) {
        EXPECT_NE(pass->name(), "occlusion");
    }
    // A ray-traced set: the set's depth is enough and is asked for.
    const Scene traced = parse("[scene]\neffects = [\"occlusion\"]\n[background]\ntype = \"gltf\"\nfile = \"s.glb\"\n");
    ASSERT_EQ(build_row_passes(traced, f).size(), 1u);
    EXPECT_TRUE(build_row_passes(traced, f).front()->wants_set_depth());
    // A picture without depth and no occluder; bad keys and quads are named.
    EXPECT_EQ(test::config_error_key([&] { parse("[scene]\neffects = [\"occlusion\"]\n"); }), "occlusion");
    EXPECT_EQ(test::config_error_key([&] { parse("[occlusion]\nbias_m = -1\n"); }), "occlusion.bias_m");
    EXPECT_EQ(test::config_error_key([&] { parse("[occlusion]\nfeather = 1\n"); }), "occlusion.feather");
    EXPECT_EQ(
        test::config_error_key([&] { parse("[[occlusion.occluder]]\na = [0, 0, 0]\nb = [1, 0, 0]\nc = [1, 0, 1]\n"); }),
        "occlusion.occluder[0].d");
    EXPECT_EQ(test::config_error_key([&] {
                  parse("[[occlusion.occluder]]\na = [0, 0, 0]\nb = [1, 0, 0]\nc = [1, 0, 1]\nd = [0, 3, 0]\n");
              }),
              "occlusion.occluder[0].d");
}

}  // namespace
}  // namespace vset::render
