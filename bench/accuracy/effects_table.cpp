// Section 8 of the accuracy table: the scene effects' quality knobs against their cost. The shadow
// (`[shadow] resolution` and `levels`): the pass's shadow against a reference computed per pixel
// (ray traced hard shadow, then a per-pixel variable Gaussian), and the pass's time per field. The
// reflection (`[reflection] resolution`, `blur_px`): the pass against the mirror chain traced per
// pixel on the simulator's ground-truth foreground, and its time per field.
#include <cmath>
#include <limits>
#include <ostream>
#include <string>
#include <vector>

#include "bench/accuracy/report.hpp"
#include "core/video_format.hpp"
#include "render/garbage_matte.hpp"
#include "render/occlusion.hpp"
#include "render/quad_raster.hpp"
#include "render/reflection.hpp"
#include "render/shadow.hpp"
#include "sim/look_at.hpp"
#include "sim/synthetic_camera.hpp"
#include "tracking/camera.hpp"

namespace vset::bench {

namespace {

using sim::look_at;

// The pass as the compositor runs it, one field: begin_field and a keyed row per field row (the
// background 0.5, the foreground and alpha 0.5, the set's depth from `set_depth` when given: field
// rows of width floats); median and p99 of 30 fields after one that builds the buffers.
template <typename Pass, typename Begin>
Stats time_pass(Pass& pass, const VideoFormat& format, Begin&& begin, const cv::Mat* set_depth = nullptr) {
    cv::Mat background(format.field_height(), 3 * format.width, CV_32FC1, cv::Scalar(0.5));
    std::vector<float> keyed(static_cast<std::size_t>(4 * format.width), 0.5f);
    return time_fields([&] {
        begin();
        for (int r = 0; r < format.field_height(); ++r) {
            float* bg = background.ptr<float>(r);
            render::KeyedRow row;
            row.row = r;
            row.width = format.width;
            row.fg_r = keyed.data();
            row.fg_g = row.fg_r + format.width;
            row.fg_b = row.fg_g + format.width;
            row.alpha = row.fg_b + format.width;
            row.bg_r = bg;
            row.bg_g = bg + format.width;
            row.bg_b = bg + 2 * format.width;
            row.set_depth = set_depth != nullptr ? set_depth->ptr<float>(r) : nullptr;
            pass.run(row);
        }
    });
}

void reflection_rows(std::ostream& md, const VideoFormat& format, const sim::SceneSettings& scene,
                     const render::TalentSettings& talent) {
    // This field's camera (parity 0) and the one that keyed the previous field (parity 1), 2 cm apart.
    const tracking::CameraState camera = look_at({0.6, -2.5, 1.9}, {0.2, 3.0, 0.4}, 1.0);
    const tracking::CameraState keyed = look_at({0.58, -2.5, 1.89}, {0.2, 3.0, 0.41}, 1.0);
    sim::SyntheticCamera sim_camera(format, scene);
    Image422 image;
    cv::Mat alpha, foreground;
    sim_camera.render(keyed, 1, 1, image, &alpha, &foreground);
    render::ReflectionSettings base;
    base.fade_m = 1.5;  // the example scene's

    md << "### The reflection (`[reflection] resolution`, `blur_px`)\n\n"
       << "The same talent and polygon; this field (parity 0) seen from (0.6, -2.5, 1.9) m looking at (0.2, 3.0, "
          "0.4), the previous field (parity 1, whose foreground is mirrored) keyed 2 cm away; opacity "
       << fixed(base.opacity, 2) << ", fade_m " << fixed(base.fade_m, 1)
       << ", the whole floor. Error: the composite on grey 0.5 against `render::reference_reflection` (per "
          "pixel: the view ray to the floor, mirrored, to the polygon and into the keyed camera, where the "
          "simulator's full-resolution ground-truth foreground and alpha are sampled bilinearly; then "
          "`cv::GaussianBlur` by blur_px at full resolution): mean and max of the largest channel difference "
          "over the pixels either changes. Time: `begin_field` (reduce the foreground's rows, warp, mask, blur, "
          "upsample the rows) plus every row's `run`, one field, median of 30 (the compositor's copy of the "
          "previous foreground is in section 3's \"+ reflection\" row).\n\n"
       << "| blur_px | resolution | mean abs error | max abs error | pixels compared | time per field median (ms) "
          "| p99 (ms) | notes |\n"
       << "|---:|---:|---:|---:|---:|---:|---:|---|\n";
    for (const double blur : {0.0, 4.0}) {
        render::ReflectionSettings s = base;
        s.blur_px = blur;
        progress("effects: reflection reference, blur_px " + fixed(blur, 1));
        const cv::Mat reference =
            render::reference_reflection(s, talent, format, camera, 0, keyed, 1, foreground, alpha);
        for (const int resolution : {1, 2, 4, 8}) {
            s.resolution = resolution;
            progress("effects: reflection, blur_px " + fixed(blur, 1) + ", resolution " + std::to_string(resolution));
            const render::ReflectionError e =
                render::reflection_error(s, talent, format, camera, 0, keyed, 1, foreground, alpha, reference);
            render::ReflectionPass pass(s, talent, format);
            const cv::Mat packed = render::pack_foreground(foreground, alpha, resolution);
            const Stats t = time_pass(pass, format, [&] {
                pass.set_foreground(packed, resolution, keyed, 1);
                pass.begin_field(camera, 0);
            });
            const bool is_default =
                resolution == render::ReflectionSettings{}.resolution && blur == render::ReflectionSettings{}.blur_px;
            md << "| " << fixed(blur, 1) << " | 1/" << resolution << " | " << fixed(e.mean_abs, 4) << " | "
               << fixed(e.max_abs, 3) << " | " << e.pixels << " | " << ms(t.median) << " | " << ms(t.p99) << " | "
               << (is_default ? "the default" : "") << " |\n";
        }
    }
    md << "\n";
}

// The garbage matte (`[garbage_matte] feather_px`): a studio corner (a 6 x 3 m back wall at 6 m and
// the floor in front of it) seen from high and wide, so the picture shows the studio past the
// wall's top and ends.
void garbage_matte_rows(std::ostream& md, const VideoFormat& format) {
    render::GarbageMatteSettings base;
    base.screens.push_back({{glm::dvec3(-3.0, 6.0, 0.0), glm::dvec3(3.0, 6.0, 0.0), glm::dvec3(3.0, 6.0, 3.0),
                             glm::dvec3(-3.0, 6.0, 3.0)}});
    base.screens.push_back({{glm::dvec3(-3.0, 1.0, 0.0), glm::dvec3(3.0, 1.0, 0.0), glm::dvec3(3.0, 6.0, 0.0),
                             glm::dvec3(-3.0, 6.0, 0.0)}});
    const tracking::CameraState camera = look_at({0.8, -3.0, 2.2}, {0.0, 6.0, 1.0}, tracking::deg_to_rad(70.0));
    progress("effects: garbage matte reference");
    const cv::Mat reference = render::reference_screen_coverage(base, format, camera, 0, 4);
    md << "### The garbage matte (`[garbage_matte] feather_px`)\n\n"
       << "One 1080i59.94 field: a studio corner (a 6 x 3 m back wall at 6 m and the floor in front of it, two "
          "quads) seen from (0.8, -3.0, 2.2) m with a 70 deg lens, so the picture shows the studio over the wall "
          "and past its ends. Error: the matte against the screen's coverage of each pixel by 4 x 4 view rays "
          "(`render::reference_screen_coverage`): mean absolute difference over the field (the feather softens "
          "on purpose: it is the price of an edge that does not alias). Time: `begin_field` (project, fill, "
          "feather) plus every row's `run` on a keyed row, median of 30, on the field thread.\n\n"
       << "| feather_px | mean abs difference from the coverage | time per field median (ms) | p99 (ms) | notes |\n"
       << "|---:|---:|---:|---:|---|\n";
    for (const double feather : {0.0, 1.5, 4.0}) {
        render::GarbageMatteSettings s = base;
        s.feather_px = feather;
        progress("effects: garbage matte, feather " + fixed(feather, 1));
        render::GarbageMattePass pass(s, format);
        const Stats t = time_pass(pass, format, [&] {
            pass.begin_field(camera, 0, render::PreviousField{cv::Mat(), cv::Mat(), 0});
        });
        double diff = 0.0;
        for (int r = 0; r < reference.rows; ++r) {
            for (int x = 0; x < reference.cols; ++x) {
                diff += std::abs(pass.matte().at<std::uint8_t>(r, x) / 255.0 - reference.at<float>(r, x));
            }
        }
        md << "| " << fixed(feather, 1) << " | " << fixed(diff / static_cast<double>(reference.total()), 4) << " | "
           << ms(t.median) << " | " << ms(t.p99) << " | "
           << (feather == render::GarbageMatteSettings{}.feather_px ? "the default" : "") << " |\n";
    }
    md << "\n";
}

// The occlusion (`[occlusion] feather_m`, `feather_px`, and the set's depth against occluder
// quads): a desk (front face and top) between the camera and the talent, a flat behind it and a
// side flat through the talent's plane.
void occlusion_rows(std::ostream& md, const VideoFormat& format) {
    const tracking::CameraState camera = look_at({0.6, -2.5, 1.9}, {0.2, 3.0, 0.8}, 1.0);
    const render::TalentSettings talent;  // at (0, 3.5)
    const std::vector<render::ScreenQuad> quads = {
        {{glm::dvec3(-0.8, 2.6, 0.0), glm::dvec3(0.8, 2.6, 0.0), glm::dvec3(0.8, 2.6, 0.9),
          glm::dvec3(-0.8, 2.6, 0.9)}},
        {{glm::dvec3(-0.8, 2.6, 0.9), glm::dvec3(0.8, 2.6, 0.9), glm::dvec3(0.8, 3.1, 0.9),
          glm::dvec3(-0.8, 3.1, 0.9)}},
        {{glm::dvec3(1.0, 5.0, 0.0), glm::dvec3(2.0, 5.0, 0.0), glm::dvec3(2.0, 5.0, 2.5), glm::dvec3(1.0, 5.0, 2.5)}},
        // A side flat through the talent's plane: where it crosses, the depth feather decides.
        {{glm::dvec3(-0.9, 2.5, 0.0), glm::dvec3(-0.9, 5.0, 0.0), glm::dvec3(-0.9, 5.0, 2.2),
          glm::dvec3(-0.9, 2.5, 2.2)}},
    };
    // The set's depth as the ray-traced set gives it: the same pieces, one ray per pixel centre.
    progress("effects: occlusion, set depth");
    const tracking::Intrinsics k = render::intrinsics_of(camera, format);
    const render::FieldLines lines = render::field_lines(format, 0);
    const glm::dvec3 forward = glm::normalize(camera.pose.orientation) * glm::dvec3(0.0, 1.0, 0.0);
    cv::Mat depth(format.field_height(), format.width, CV_32FC1);
    for (int r = 0; r < depth.rows; ++r) {
        for (int x = 0; x < depth.cols; ++x) {
            const glm::dvec3 d =
                tracking::ray_direction(k, camera.pose.orientation, x + 0.5, lines.a * (r + 0.5) + lines.b);
            double t = std::numeric_limits<double>::infinity();
            for (const render::ScreenQuad& q : quads) {
                const double hit = render::ray_meets_quad(camera.pose.position, d, q);
                t = hit > 0.0 ? std::min(t, hit) : t;
            }
            depth.at<float>(r, x) = static_cast<float>(t * glm::dot(d, forward));
        }
    }
    md << "### The occlusion (`[occlusion] feather_m`, `feather_px`; the set's depth or occluder quads)\n\n"
       << "One 1080i59.94 field from (0.6, -2.5, 1.9) m looking at (0.2, 3.0, 0.8), the talent's polygon at (0, "
          "3.5); a 1.6 m desk (front face at y = 2.6, top at 0.9 m) in front of it, a flat behind (y = 5) and a side "
          "flat "
          "through the polygon's plane (x = -0.9, y 2.5..5), bias_m "
       << fixed(render::OcclusionSettings{}.bias_m, 2)
       << ". \"set depth\": the pieces as a ray-traced set's depth (one sample per pixel centre); \"quads\": the "
          "same pieces as `[[occlusion.occluder]]`s. Error: the visibility the pass leaves on alpha 1 against "
          "`render::reference_visibility` (4 x 4 view rays per pixel, ray-plane intersections, the same bias and "
          "feather_m): mean absolute difference over the pixels where either hides some of the talent, and over "
          "the edge pixels alone (the reference strictly between 0 and 1). Time: `begin_field` plus every row's "
          "`run`, median of 30, on the field thread.\n\n"
       << "| occluders | feather_m | feather_px | mean abs error | mean abs error at edges | edge pixels | time per "
          "field median (ms) | p99 (ms) | notes |\n"
       << "|---|---:|---:|---:|---:|---:|---:|---:|---|\n";
    for (const double feather_m : {0.0, 0.05}) {
        render::OcclusionSettings base;
        base.feather_m = feather_m;
        progress("effects: occlusion reference, feather_m " + fixed(feather_m, 2));
        const cv::Mat reference = render::reference_visibility(base, quads, talent, format, camera, 0, 4);
        struct Case {
            const char* what;
            bool set_depth;
            bool quads;
            double feather_px;
        };
        for (const Case c :
             {Case{"set depth", true, false, 0.0}, Case{"quads", false, true, 0.0}, Case{"quads", false, true, 1.0},
              Case{"quads", false, true, 2.0}, Case{"set depth + quads", true, true, 1.0}}) {
            render::OcclusionSettings s = base;
            s.feather_px = c.feather_px;
            if (c.quads) {
                s.occluders = quads;
            }
            progress(std::string("effects: occlusion, ") + c.what + ", feather_px " + fixed(c.feather_px, 1));
            render::OcclusionPass pass(s, talent, format, c.set_depth);
            const render::PreviousField none{cv::Mat(), cv::Mat(), 0};
            // The visibility: one field on alpha 1.
            cv::Mat visibility(depth.rows, depth.cols, CV_32FC1);
            std::vector<float> keyed(static_cast<std::size_t>(4 * format.width));
            pass.begin_field(camera, 0, none);
            for (int r = 0; r < depth.rows; ++r) {
                std::fill(keyed.begin(), keyed.end(), 1.f);
                float* p = keyed.data();
                const int w = format.width;
                render::KeyedRow row{r, w, p, p + w, p + 2 * w, p + 3 * w, p, p, p};
                row.set_depth = c.set_depth ? depth.ptr<float>(r) : nullptr;
                pass.run(row);
                std::copy(row.alpha, row.alpha + w, visibility.ptr<float>(r));
            }
            double sum = 0.0, edge_sum = 0.0;
            long n = 0, edges = 0;
            for (int r = 0; r < depth.rows; ++r) {
                for (int x = 0; x < depth.cols; ++x) {
                    const float ref = reference.at<float>(r, x);
                    const float got = visibility.at<float>(r, x);
                    if (ref < 1.f || got < 1.f) {
                        sum += std::abs(ref - got);
                        ++n;
                    }
                    if (ref > 0.f && ref < 1.f) {
                        edge_sum += std::abs(ref - got);
                        ++edges;
                    }
                }
            }
            const Stats t = time_pass(
                pass, format, [&] { pass.begin_field(camera, 0, none); }, c.set_depth ? &depth : nullptr);
            const render::OcclusionSettings defaults;
            const bool is_default =
                feather_m == defaults.feather_m && (!c.quads || c.feather_px == defaults.feather_px);
            md << "| " << c.what << " | " << fixed(feather_m, 2) << " | " << (c.quads ? fixed(c.feather_px, 1) : "-")
               << " | " << fixed(n > 0 ? sum / static_cast<double>(n) : 0.0, 4) << " | "
               << fixed(edges > 0 ? edge_sum / static_cast<double>(edges) : 0.0, 4) << " | " << edges << " | "
               << ms(t.median) << " | " << ms(t.p99) << " | " << (is_default ? "the default" : "") << " |\n";
        }
    }
    md << "\n";
}

}  // namespace

void effects_table(std::ostream& md, const sim::SceneSettings& scene) {
    const VideoFormat format = *find_format("1080i59.94");
    // A camera that sees the talent's feet and the floor beside them; the simulator's talent.
    const tracking::CameraState camera = sim::look_at({0.6, -2.5, 1.9}, {0.2, 3.0, 0.8}, 1.0);
    sim::SyntheticCamera sim_camera(format, scene);
    Image422 image;
    cv::Mat alpha;
    sim_camera.render(camera, 0, 1, image, &alpha);
    cv::Mat matte;
    alpha.convertTo(matte, CV_8UC1, 255.0);
    render::TalentSettings talent;
    talent.position = {scene.talent_position.x, scene.talent_position.y};
    talent.width_m = 1.2;
    talent.height_m = 2.0;
    render::ShadowSettings base;
    base.light_direction = {0.6, -1.0, -1.1};  // the example scene's light: the shadow falls forward and right

    md << "## 8. Scene effects: the shadow (`[shadow] resolution`, `levels`)\n\n"
       << "One 1080i59.94 field: the simulated talent (matte from `sim::SyntheticCamera`'s ground-truth alpha) "
          "seen from (0.6, -2.5, 1.9) m looking at (0.2, 3.0, 0.8), its video polygon "
       << fixed(talent.width_m, 1) << " x " << fixed(talent.height_m, 1) << " m at (" << fixed(talent.position.x, 1)
       << ", " << fixed(talent.position.y, 1)
       << "), the example scene's light (0.6, -1.0, -1.1), softness as in the row, max_sigma_m "
       << fixed(base.max_sigma_m, 2)
       << ". Error: the shadow the pass applies (strength 1) against `render::reference_shadow` (per pixel: "
          "the view ray to the floor, back along the light to the polygon and into the matte, then each pixel "
          "convolved with its own Gaussian, cut at 4 sigma): mean and max absolute difference over the pixels "
          "where either has shadow. Time: `begin_field` (reduce the matte, warp, blur the levels) plus every "
          "row's `run`, one field, median of 30, on the field thread (the warp and blurs use OpenCV's pool).\n\n"
       << "| softness (m/m) | resolution | levels | mean abs error | max abs error | pixels compared | time per "
          "field median (ms) | p99 (ms) | notes |\n"
       << "|---:|---:|---:|---:|---:|---:|---:|---:|---|\n";
    for (const double softness : {0.05, 0.15}) {
        render::ShadowSettings s = base;
        s.softness = softness;
        progress("effects: shadow reference, softness " + fixed(softness, 2));
        const cv::Mat reference = render::reference_shadow(s, talent, format, camera, 0, matte);
        for (const int resolution : {1, 2, 4, 8}) {
            for (const int levels : {1, 2, 4, 8}) {
                s.resolution = resolution;
                s.levels = levels;
                progress("effects: shadow, softness " + fixed(softness, 2) + ", resolution " +
                         std::to_string(resolution) + ", levels " + std::to_string(levels));
                const render::ShadowError e = render::shadow_error(s, talent, format, camera, 0, matte, reference);
                render::ShadowPass pass(s, talent, format);
                const Stats t = time_pass(pass, format, [&] { pass.begin_field(camera, 0, matte); });
                const bool is_default = resolution == render::ShadowSettings{}.resolution &&
                                        levels == render::ShadowSettings{}.levels &&
                                        softness == render::ShadowSettings{}.softness;
                md << "| " << fixed(softness, 2) << " | 1/" << resolution << " | " << levels << " | "
                   << fixed(e.mean_abs, 4) << " | " << fixed(e.max_abs, 3) << " | " << e.pixels << " | " << ms(t.median)
                   << " | " << ms(t.p99) << " | " << (is_default ? "the default" : "") << " |\n";
            }
        }
    }
    md << "\n";
    reflection_rows(md, format, scene, talent);
    garbage_matte_rows(md, format);
    occlusion_table(md);
}

void occlusion_table(std::ostream& md) {
    occlusion_rows(md, *find_format("1080i59.94"));
}

}  // namespace vset::bench
