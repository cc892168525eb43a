// Section 8 of the accuracy table: the scene effects' quality knobs against their cost. The shadow
// (`[shadow] resolution` and `levels`): the pass's shadow against a reference computed per pixel
// (ray traced hard shadow, then a per-pixel variable Gaussian), and the pass's time per field.
#include <cmath>
#include <ostream>
#include <string>
#include <vector>

#include "bench/accuracy/report.hpp"
#include "sim/look_at.hpp"
#include "core/video_format.hpp"
#include "render/shadow.hpp"
#include "sim/synthetic_camera.hpp"
#include "tracking/camera.hpp"

namespace vset::bench {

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
                // The pass as the compositor runs it: a background row per field row.
                render::ShadowPass pass(s, talent, format);
                cv::Mat background(format.field_height(), 3 * format.width, CV_32FC1, cv::Scalar(0.5));
                std::vector<double> ns;
                for (int i = 0; i < 31; ++i) {
                    const auto t0 = SteadyClock::now();
                    pass.begin_field(camera, 0, matte);
                    for (int r = 0; r < format.field_height(); ++r) {
                        float* bg = background.ptr<float>(r);
                        render::KeyedRow row;
                        row.row = r;
                        row.width = format.width;
                        row.bg_r = bg;
                        row.bg_g = bg + format.width;
                        row.bg_b = bg + 2 * format.width;
                        pass.run(row);
                    }
                    if (i > 0) {  // the first field builds the levels' buffers
                        ns.push_back(elapsed_ns(t0, SteadyClock::now()));
                    }
                }
                const Stats t = summarize(ns);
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
}

}  // namespace vset::bench
