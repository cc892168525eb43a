// Section 7 of the accuracy table: the keyers side by side (render.keyer.type), and FFmpeg's
// chromakey + despill on the same fields.
//
// Every keyer keys the same simulated 1080i fields, decoded as the compositor decodes them, and
// is scored against the simulator's ground truth: alpha (SAD, MSE, edges) and the composite over
// a flat grey set in linear light. The clean-plate keyer gets a plate of each field's own view,
// rendered with the talent out of the picture and averaged over four noisy renders: the locked-off
// camera it is made for. FFmpeg is run as a user would run it: the backing's R'G'B' as the key
// colour, its output converted to RGBA with the BT.709 matrix.
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <ostream>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "bench/accuracy/report.hpp"
#include "core/colour.hpp"
#include "core/row_codec.hpp"
#include "core/time.hpp"
#include "core/video_format.hpp"
#include "render/keyer.hpp"
#include "render/keyers.hpp"
#include "sim/camera_script.hpp"
#include "sim/synthetic_camera.hpp"

namespace vset::bench {

namespace {

constexpr int kFields = 12;
constexpr int kPlateRenders = 4;
constexpr float kSetGrey = 0.18f;  // the flat set the composites are scored over (linear)

struct Truth {
    VideoField live;
    cv::Mat alpha;       // CV_32FC1
    cv::Mat foreground;  // CV_32FC3, premultiplied linear
    cv::Mat edge;        // CV_8UC1: 0 < alpha < 1, dilated by one pixel
    render::CleanPlate plate;
};

struct Score {
    std::vector<double> sad;  // per field, / 1000
    double sum_sq = 0.0;
    double sum_abs_edge = 0.0;
    double sum_composite = 0.0;  // mean over channels of |composite - true composite|
    std::uint64_t pixels = 0;
    std::uint64_t edge_pixels = 0;
    std::vector<double> field_ns;
};

void score_field(const cv::Mat& alpha, const cv::Mat& fg, const cv::Mat* shadow, const Truth& t, Score& s) {
    double sad = 0.0;
    for (int r = 0; r < alpha.rows; ++r) {
        const float* a = alpha.ptr<float>(r);
        const float* f = fg.ptr<float>(r);
        const float* sh = shadow ? shadow->ptr<float>(r) : nullptr;
        const float* ta = t.alpha.ptr<float>(r);
        const float* tf = t.foreground.ptr<float>(r);
        const std::uint8_t* e = t.edge.ptr<std::uint8_t>(r);
        for (int c = 0; c < alpha.cols; ++c) {
            const double err = std::abs(static_cast<double>(a[c]) - ta[c]);
            sad += err;
            s.sum_sq += err * err;
            if (e[c] != 0) {
                s.sum_abs_edge += err;
                ++s.edge_pixels;
            }
            const double lit = sh ? 1.0 - sh[c] : 1.0;
            double comp = 0.0;
            for (int k = 0; k < 3; ++k) {
                const double got = f[3 * c + k] + (1.0 - a[c]) * lit * kSetGrey;
                const double want = tf[3 * c + k] + (1.0 - ta[c]) * kSetGrey;
                comp += std::abs(got - want);
            }
            s.sum_composite += comp / 3.0;
        }
    }
    s.pixels += alpha.total();
    s.sad.push_back(sad / 1000.0);
}

std::vector<Truth> render_truth(const VideoFormat& format, const sim::SceneSettings& scene) {
    const sim::CameraScript script = sim::CameraScript::default_move();
    const TickClock clock(format.field_rate());
    const auto per_loop = static_cast<std::int64_t>(std::ceil(script.period_s() * format.field_rate().value()));
    const std::int64_t n0 = clock.first_tick_at_or_after(100'000'000'000);
    sim::SyntheticCamera camera(format, scene);
    sim::SceneSettings empty = scene;
    empty.talent_position.y = -1000.0;  // behind every camera that looks along +Y: the empty screen
    std::vector<Truth> out;
    for (int i = 0; i < kFields; ++i) {
        const std::int64_t n = n0 + per_loop * i / kFields;
        const MonoInstant capture{clock.instant_ns(n)};
        Truth t;
        camera.render_field(script, n, capture, t.live, &t.alpha, &t.foreground);
        const cv::Mat partial = (t.alpha > 0.f) & (t.alpha < 1.f);
        cv::dilate(partial, t.edge, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3)));
        std::vector<VideoField> plates(kPlateRenders);
        for (int k = 0; k < kPlateRenders; ++k) {
            empty.noise_seed = scene.noise_seed + 1000 + static_cast<std::uint64_t>(k);
            sim::SyntheticCamera plate_camera(format, empty);
            plate_camera.render_field(script, n, capture, plates[static_cast<std::size_t>(k)]);
        }
        t.plate = render::clean_plate_from_fields(plates, format.matrix);
        out.push_back(std::move(t));
    }
    return out;
}

struct Variant {
    std::string label;
    render::KeyerSettings settings;
};

// FFmpeg's chromakey (+ despill) over every field in one run; alpha and premultiplied linear
// foreground per field, and the run's wall time per field. False when ffmpeg is not there.
struct FfmpegResult {
    std::vector<cv::Mat> alpha, foreground;
    double seconds_per_field = 0.0;
};

bool run_ffmpeg(const std::vector<Truth>& truth, const VideoFormat& format, const Rgb& backing, double similarity,
                double blend, const std::filesystem::path& dir, FfmpegResult& out) {
    const std::filesystem::path in = dir / "live.yuv";
    const std::filesystem::path rgba = dir / "keyed.rgba";
    {
        std::ofstream f(in, std::ios::binary);
        for (const Truth& t : truth) {
            for (const cv::Mat* plane : {&t.live.image.y, &t.live.image.cb, &t.live.image.cr}) {
                for (int r = 0; r < plane->rows; ++r) {
                    f.write(reinterpret_cast<const char*>(plane->ptr(r)), static_cast<std::streamsize>(plane->cols));
                }
            }
        }
    }
    char colour[16];
    std::snprintf(colour, sizeof colour, "0x%02X%02X%02X", static_cast<int>(std::lround(oetf_709(backing.r) * 255.f)),
                  static_cast<int>(std::lround(oetf_709(backing.g) * 255.f)),
                  static_cast<int>(std::lround(oetf_709(backing.b) * 255.f)));
    const std::string size = std::to_string(format.width) + "x" + std::to_string(format.field_height());
    const std::string cmd = "ffmpeg -v error -nostdin -y -f rawvideo -pix_fmt yuv422p -s " + size + " -i " +
                            in.string() + " -filter_threads 2 -vf chromakey=color=" + colour +
                            ":similarity=" + fixed(similarity, 3) + ":blend=" + fixed(blend, 3) +
                            ",scale=in_color_matrix=bt709:in_range=tv,format=rgba,despill=type=green -f rawvideo " +
                            rgba.string() + " 2>&1";
    const auto t0 = SteadyClock::now();
    const int status = std::system(cmd.c_str());
    const double seconds = elapsed_ns(t0, SteadyClock::now()) * 1e-9;
    if (status != 0) {
        return false;
    }
    std::ifstream f(rgba, std::ios::binary);
    cv::Mat px(format.field_height(), format.width, CV_8UC4);
    for (std::size_t i = 0; i < truth.size(); ++i) {
        f.read(reinterpret_cast<char*>(px.data), static_cast<std::streamsize>(px.total() * 4));
        if (!f) {
            return false;
        }
        cv::Mat a(px.rows, px.cols, CV_32FC1);
        cv::Mat fg(px.rows, px.cols, CV_32FC3);
        for (int r = 0; r < px.rows; ++r) {
            const std::uint8_t* p = px.ptr<std::uint8_t>(r);
            float* pa = a.ptr<float>(r);
            float* pf = fg.ptr<float>(r);
            for (int c = 0; c < px.cols; ++c) {
                pa[c] = static_cast<float>(p[4 * c + 3]) / 255.f;
                for (int k = 0; k < 3; ++k) {
                    pf[3 * c + k] = inverse_oetf_709(static_cast<float>(p[4 * c + k]) / 255.f) * pa[c];
                }
            }
        }
        out.alpha.push_back(std::move(a));
        out.foreground.push_back(std::move(fg));
    }
    out.seconds_per_field = seconds / static_cast<double>(truth.size());
    return true;
}

void row(std::ostream& md, const std::string& label, const Score& s, const std::string& time, const std::string& note) {
    const Stats sad = summarize(s.sad);
    md << "| " << label << " | " << fixed(sad.mean, 2) << " | "
       << fixed(1e3 * s.sum_sq / static_cast<double>(std::max<std::uint64_t>(s.pixels, 1)), 3) << " | "
       << fixed(s.sum_abs_edge / static_cast<double>(std::max<std::uint64_t>(s.edge_pixels, 1)), 4) << " | "
       << fixed(1e3 * s.sum_composite / static_cast<double>(std::max<std::uint64_t>(s.pixels, 1)), 3) << " | " << time
       << " | " << note << " |\n";
}

}  // namespace

void keyer_table(std::ostream& md, const sim::SceneSettings& base_scene, const render::KeyerSettings& configured) {
    const VideoFormat format = *find_format("1080i59.94");
    const RowCodec codec(format.matrix);
    struct Case {
        std::string name;
        double unevenness;
    };
    md << "## 7. Keyers side by side (`render.keyer.type`), and FFmpeg\n\n"
       << "Each keyer keys the same " << kFields
       << " 1080i59.94 fields of the default move from `sim::SyntheticCamera` (the scene of the section above; "
          "the screen lit 1 +- the unevenness of the row's case), decoded as the compositor decodes them, with the "
          "`[render.keyer]` settings above and only the type (and where shown the gain) changed. Scored against "
          "the simulator's ground truth: SAD/1000 of alpha per field (mean), alpha MSE (x 1e-3), alpha MAE over "
          "the edge region, and the composite error: mean |composite - true composite| over the pixels and "
          "channels (x 1e-3, linear light) over a flat "
       << fixed(kSetGrey, 2)
       << " grey set, with the clean-plate keyer's shadow matte applied to the set. The clean-plate keyer gets a "
          "plate of each field's own view (the talent out of the picture, "
       << kPlateRenders
       << " noisy renders averaged): what a locked-off camera gives it. Time: decode + key of one field on one "
          "thread (`render::key_field`), median over the fields; the compositor spreads the same work over both "
          "cores. FFmpeg 5.1: `chromakey` with the backing's R'G'B' as the key colour (its documented BT.601 "
          "conversion of that colour), then `scale` (BT.709, limited range) to RGBA and `despill=type=green`, two "
          "filter threads; time: the wall time of one ffmpeg run over all the fields, per field (process start "
          "included, so a little high).\n\n";
    for (const Case& cs :
         {Case{"screen lit 1 +- " + fixed(base_scene.unevenness, 2) + " (the studio)", base_scene.unevenness},
          Case{"screen lit 1 +- 0.30 (a poorly lit screen)", 0.30}}) {
        sim::SceneSettings scene = base_scene;
        scene.unevenness = cs.unevenness;
        progress("keyers: " + cs.name + ": rendering");
        const std::vector<Truth> truth = render_truth(format, scene);
        md << "### " << cs.name << "\n\n"
           << "| keyer | SAD/1000 per field | alpha MSE (x 1e-3) | alpha MAE, edge | composite error (x 1e-3) | "
              "time per field (ms) | notes |\n"
           << "|---|---:|---:|---:|---:|---:|---|\n";
        std::vector<Variant> variants;
        const auto with = [&](render::KeyerType type, float gain) {
            render::KeyerSettings k = configured;
            k.type = type;
            k.gain = gain;
            return k;
        };
        variants.push_back({"linear, gain " + fixed(configured.gain, 1) + " (configured)",
                            with(render::KeyerType::linear, configured.gain)});
        variants.push_back(
            {"binary, gain " + fixed(configured.gain, 1) + ", threshold " + fixed(configured.threshold, 2),
             with(render::KeyerType::binary, configured.gain)});
        variants.push_back({"clean plate, gain 1.0", with(render::KeyerType::clean_plate, 1.0f)});
        variants.push_back(
            {"clean plate, gain " + fixed(configured.gain, 1), with(render::KeyerType::clean_plate, configured.gain)});
        for (const Variant& v : variants) {
            progress("keyers: " + cs.name + ": " + v.label);
            Score s;
            cv::Mat alpha, fg, shadow;
            for (const Truth& t : truth) {
                const std::unique_ptr<render::Keyer> keyer = render::make_keyer(v.settings, format.matrix, &t.plate);
                const auto t0 = SteadyClock::now();
                render::key_field(*keyer, codec, t.live, alpha, fg, keyer->has_shadow_matte() ? &shadow : nullptr);
                s.field_ns.push_back(elapsed_ns(t0, SteadyClock::now()));
                score_field(alpha, fg, keyer->has_shadow_matte() ? &shadow : nullptr, t, s);
            }
            const std::string note =
                v.settings.type == render::KeyerType::clean_plate ? "a plate of the field's own view" : "";
            row(md, v.label, s, ms(summarize(s.field_ns).median), note);
        }
        const std::filesystem::path dir = std::filesystem::temp_directory_path() / "vset-accuracy-ffmpeg";
        std::filesystem::create_directories(dir);
        for (const auto& [similarity, blend] :
             std::vector<std::pair<double, double>>{{0.06, 0.04}, {0.10, 0.05}, {0.15, 0.10}}) {
            const std::string label =
                "FFmpeg chromakey (similarity " + fixed(similarity, 2) + ", blend " + fixed(blend, 2) + ") + despill";
            progress("keyers: " + cs.name + ": " + label);
            FfmpegResult r;
            if (!run_ffmpeg(truth, format, configured.backing, similarity, blend, dir, r)) {
                md << "| " << label << " | | | | | | ffmpeg not found or failed |\n";
                continue;
            }
            Score s;
            for (std::size_t i = 0; i < truth.size(); ++i) {
                score_field(r.alpha[i], r.foreground[i], nullptr, truth[i], s);
            }
            row(md, label, s, fixed(r.seconds_per_field * 1e3, 2), "8-bit RGBA out; two filter threads");
        }
        std::filesystem::remove_all(dir);
        md << "\n";
    }
}

}  // namespace vset::bench
