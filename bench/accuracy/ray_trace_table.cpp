// Section 10 of the accuracy table: the ray-traced polygonal set (`[background] type = "gltf"`).
// Its knobs against their cost: area-light samples and the mirror bounce (the picture with N
// samples against a converged one, 1024 samples, on a grid of pixels, and the time of one field),
// one-bounce indirect light (against 256 light samples and 256 indirect rays), and the render
// cache's budget on a pan (against the full render and the converged one).
#include <algorithm>
#include <cmath>
#include <ostream>
#include <string>
#include <vector>

#include "bench/accuracy/report.hpp"
#include "core/video_format.hpp"
#include "render/gltf_set.hpp"
#include "render/render_cache.hpp"
#include "sim/look_at.hpp"
#include "tracking/camera.hpp"

namespace vset::bench {

namespace {

constexpr int kConvergedSamples = 1024;
constexpr int kGridStep = 8;  // the error is measured on every 8th pixel of every 8th row

// The displayed (exposed, tone-mapped) values of the pixels on the grid, traced one by one with
// the set's current samples and another jitter than render_planar's.
std::vector<float> converged_grid(const render::GltfSet& set, const tracking::CameraState& camera, const VideoFormat& f,
                                  int parity = 0) {
    const render::FieldRays rays(camera, f, parity);
    std::vector<float> out;
    for (int r = 0; r < f.field_height(); r += kGridStep) {
        for (int c = 0; c < f.width; c += kGridStep) {
            const glm::vec3 l =
                set.display(set.radiance(rays.eye, rays.direction(c, r), rays.seed(c, r) ^ 0x5bd1e995u));
            out.insert(out.end(), {l.r, l.g, l.b});
        }
    }
    return out;
}

struct Error {
    double rms = 0.0;
    double psnr_db = 0.0;
};

Error grid_error(const cv::Mat& planar, const VideoFormat& f, const std::vector<float>& reference) {
    double sum = 0.0;
    std::size_t i = 0;
    for (int r = 0; r < f.field_height(); r += kGridStep) {
        const float* row = planar.ptr<float>(r);
        for (int c = 0; c < f.width; c += kGridStep) {
            for (int ch = 0; ch < 3; ++ch) {
                const double e = row[ch * f.width + c] - reference[i++];
                sum += e * e;
            }
        }
    }
    Error e;
    e.rms = std::sqrt(sum / static_cast<double>(reference.size()));
    e.psnr_db = e.rms > 0.0 ? 20.0 * std::log10(1.0 / e.rms) : 99.0;
    return e;
}

// Time of one render_planar of field 0, median of 3 (1 above 2 s).
double field_ms_median(const render::GltfSet& set, const tracking::CameraState& camera, const VideoFormat& f,
                       cv::Mat& out) {
    std::vector<double> ns;
    for (int i = 0; i < 3; ++i) {
        const auto t0 = SteadyClock::now();
        set.render_planar(camera, f, 0, out);
        ns.push_back(elapsed_ns(t0, SteadyClock::now()));
        if (ns.back() > 2e9) {
            break;
        }
    }
    return summarize(ns).median;
}

// One-bounce diffuse interreflection (`indirect_samples`) at the default 16 light samples against
// a reference of 256 light samples and 256 indirect rays.
void indirect_rows(std::ostream& md, render::GltfSet& set, const tracking::CameraState& camera) {
    constexpr int kReferenceIndirect = 256;
    const VideoFormat f = *find_format("1080i59.94");
    set.set_mirror(true);
    set.set_light_samples(256);
    set.set_indirect_samples(kReferenceIndirect);
    progress("raytrace: indirect reference");
    const std::vector<float> reference = converged_grid(set, camera, f);
    md << "One-bounce indirect light (`indirect_samples`: cosine-weighted rays from the surface a view ray meets, "
          "each surface they meet shaded by its direct light with one sample per area light; plain Monte Carlo), "
          "16 light samples, mirror on, 1080i59.94; error against "
       << kReferenceIndirect << " light samples and " << kReferenceIndirect
       << " indirect rays (other jitter) on the same grid; 0 is the picture without indirect light, so its error is "
          "the light it leaves out.\n\n"
       << "| indirect_samples | RMS error (x 1e-3) | PSNR (dB) | ms per field |\n"
       << "|---:|---:|---:|---:|\n";
    set.set_light_samples(16);
    for (const int n : {0, 1, 4, 16}) {
        set.set_indirect_samples(n);
        progress("raytrace: indirect " + std::to_string(n));
        cv::Mat out;
        const double median = field_ms_median(set, camera, f, out);
        const Error e = grid_error(out, f, reference);
        md << "| " << n << " | " << fixed(e.rms * 1e3, 2) << " | " << fixed(e.psnr_db, 1) << " | " << ms(median)
           << " |\n";
    }
    set.set_indirect_samples(0);
    md << "\n";
}

// The render cache (render/render_cache.hpp) on a pan: error of its last field against the full
// render of that field, and its time per field once warm.
void render_cache_rows(std::ostream& md, render::GltfSet& set, const tracking::CameraState& start) {
    constexpr int kFields = 30;
    constexpr double kPanDegPerField = 20.0 / 59.94;  // a 20 deg/s pan
    set.set_light_samples(16);
    set.set_mirror(true);
    const auto at = [&](int field) {
        tracking::CameraState c = start;
        const tracking::PanTiltRoll a = tracking::ptr_from_orientation(start.pose.orientation);
        c.pose.orientation =
            tracking::orientation_from_ptr({a.pan + tracking::deg_to_rad(kPanDegPerField * field), a.tilt, a.roll});
        return c;
    };
    md << "Render cache (`render::RenderCache`, `[background] cache_budget`): the same set (16 samples, mirror on) on "
          "a 20 deg/s pan, "
       << kFields
       << " fields, field parity alternating on 1080i. Each field reprojects the last field's samples, gives each "
          "pixel left without one the last field's sample its view ray meets (one ray, no shading), and traces a "
          "budget of pixels: the remaining holes, then the edges (a sample off its pixel's ray where the colour "
          "changes by more than 0.05 to a neighbour), then a refresh cursor through every pixel. Error of the last "
          "field, RMS over R, G, B: against the full 16-sample render of that field (every pixel; a reprojected "
          "sample keeps the jitter of the pixel it was traced for, so even a right one differs by two independent "
          "16-sample noises), and against "
       << kConvergedSamples
       << " samples on the grid of the table above (the full render's own error is the first "
          "row of each format); PSNR of the latter; in that field the share of pixels that were "
          "holes left to neighbour filling. Time: median and max of fields 2 to "
       << kFields << " (the first traces everything); the full render's is its one field.\n\n"
       << "| format | budget (pixels per field) | RMS against the full render (x 1e-3) | RMS against converged (x "
          "1e-3) "
          "| PSNR (dB) | holes filled | ms per field median | max |\n"
       << "|---|---:|---:|---:|---:|---:|---:|---:|\n";
    for (const char* name : {"1080i59.94", "720p59.94"}) {
        const VideoFormat f = *find_format(name);
        const int pixels = f.width * f.field_height();
        const int last = kFields - 1;
        progress(std::string("raytrace: cache converged reference, ") + name);
        set.set_light_samples(kConvergedSamples);
        const std::vector<float> converged = converged_grid(set, at(last), f, last % 2);
        set.set_light_samples(16);
        progress(std::string("raytrace: cache reference, ") + name);
        cv::Mat full;
        const auto t_full = SteadyClock::now();
        set.render_planar(at(last), f, last % 2, full);
        const double full_ns = elapsed_ns(t_full, SteadyClock::now());
        const Error full_error = grid_error(full, f, converged);
        md << "| " << name << " | full render (every pixel) | 0 | " << fixed(full_error.rms * 1e3, 2) << " | "
           << fixed(full_error.psnr_db, 1) << " | 0 % | " << ms(full_ns) << " | |\n";
        for (const double share : {0.02, 0.05, 0.1, 0.25}) {
            const int budget = static_cast<int>(share * pixels);
            progress(std::string("raytrace: cache ") + name + ", budget " + std::to_string(budget));
            render::RenderCache cache(set, budget);
            cv::Mat out;
            std::vector<double> ns;
            for (int field = 0; field < kFields; ++field) {
                const auto t0 = SteadyClock::now();
                cache.render_planar(at(field), f, field % 2, out);
                if (field > 0) {
                    ns.push_back(elapsed_ns(t0, SteadyClock::now()));
                }
            }
            const double rms = cv::norm(out, full, cv::NORM_L2) / std::sqrt(static_cast<double>(out.total()));
            const Error e = grid_error(out, f, converged);
            const Stats t = summarize(ns);
            md << "| " << name << " | " << budget << " (" << fixed(share * 100.0, 0) << " %) | " << fixed(rms * 1e3, 2)
               << " | " << fixed(e.rms * 1e3, 2) << " | " << fixed(e.psnr_db, 1) << " | "
               << fixed(100.0 * cache.last().filled / pixels, 2) << " % | " << ms(t.median) << " | " << ms(t.max)
               << " |\n";
        }
    }
    md << "\n";
}

}  // namespace

void ray_trace_table(std::ostream& md) {
    const std::string file = std::string(VSET_SOURCE_DIR) + "/config/scenes/studio_set.gltf";
    const tracking::CameraState camera = sim::look_at({0.3, -1.0, 1.7}, {0.0, 5.0, 0.6}, 1.0);
    render::GltfRenderSettings base;  // as config/scenes/studio_gltf.toml
    base.exposure = 1.0;
    base.ambient = {0.02f, 0.02f, 0.025f};
    base.sky = {0.05f, 0.06f, 0.09f};
    render::GltfSet set(render::load_gltf(file), base);

    md << "## 10. Ray-traced polygonal set (`[background] type = \"gltf\"`: `light_samples`, `mirror`, "
          "`indirect_samples`, `cache_budget`)\n\n"
       << "The example set config/scenes/studio_set.gltf (" << set.geometry().triangle_count()
       << " triangles: a reflective floor, mirror share 0.3, a desk, two pillars; a point light and a 2 x 1 m "
          "area light), Embree 3 with one view ray per pixel, one shadow ray per point light and `light_samples` "
          "per area light, the mirror bounce with its own shadow rays; exposure 1, ACES. Camera at (0.3, -1.0, 1.7) "
          "m looking at (0, 5, 0.6), hfov 1.0 rad. Error: the displayed (tone-mapped) values against "
       << kConvergedSamples << " samples per area light (other jitter), RMS over R, G, B of every " << kGridStep
       << "th pixel of every " << kGridStep
       << "th row, and the PSNR of that RMS (peak 1). Time: one `render_planar` of field 0 on OpenCV's pool (all "
          "cores), median of 3 (1 above 2 s). Full frames are far from a field period on two cores; the render cache "
          "rows below trace a budget of pixels per field instead.\n\n"
       << "| format | light_samples | mirror | RMS error (x 1e-3) | PSNR (dB) | ms per field |\n"
       << "|---|---:|---|---:|---:|---:|\n";
    for (const char* name : {"1080i59.94", "720p59.94"}) {
        const VideoFormat f = *find_format(name);
        for (const bool mirror : {true, false}) {
            set.set_mirror(mirror);
            set.set_light_samples(kConvergedSamples);
            progress(std::string("raytrace: converged reference, ") + name + (mirror ? ", mirror" : ", no mirror"));
            const std::vector<float> reference = converged_grid(set, camera, f);
            for (const int samples : {1, 4, 16, 64}) {
                if (!mirror && samples != 16) {
                    continue;  // the mirror's cost at the default samples is the row that matters
                }
                set.set_light_samples(samples);
                progress(std::string("raytrace: ") + name + ", " + std::to_string(samples) + " samples");
                cv::Mat out;
                const double median = field_ms_median(set, camera, f, out);
                const Error e = grid_error(out, f, reference);
                md << "| " << name << " | " << samples << " | " << (mirror ? "on" : "off") << " | "
                   << fixed(e.rms * 1e3, 2) << " | " << fixed(e.psnr_db, 1) << " | " << ms(median) << " |\n";
            }
        }
    }
    md << "\n";
    indirect_rows(md, set, camera);
    render_cache_rows(md, set, camera);
}

}  // namespace vset::bench
