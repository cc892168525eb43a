#include "render/keyer.hpp"

#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

namespace vset::render {

namespace {

void validate(const KeyerSettings& s, const std::function<void(const char*, const std::string&)>& fail) {
    const float level = s.backing.g - std::max(s.backing.r, s.backing.b);
    if (!(level >= kMinScreenLevel)) {
        fail("backing", "a green backing needs G - max(R, B) >= 0.02 (linear)");
    }
    if (!(s.gain > 0.f)) {
        fail("gain", "must be positive");
    }
    if (!(s.black_clip >= 0.f && s.white_clip <= 1.f && s.white_clip - s.black_clip >= 0.05f)) {
        fail("white_clip", "needs 0 <= black_clip and black_clip + 0.05 <= white_clip <= 1");
    }
    if (!(s.spill >= 0.f && s.spill <= 1.f)) {
        fail("spill", "must be in [0, 1]");
    }
    if (!(s.desaturation >= 0.f && s.desaturation <= 1.f)) {
        fail("desaturation", "must be in [0, 1]");
    }
    if (!(s.threshold > 0.f && s.threshold <= 1.f)) {
        fail("threshold", "must be in (0, 1]: 0 would key every grey to transparent");
    }
    if (!(s.shadow_floor >= 0.f && s.shadow_floor <= 0.5f)) {
        fail("shadow_floor", "must be in [0, 0.5]");
    }
}

KeyerType keyer_type_from(const std::string& name) {
    if (name == "binary") {
        return KeyerType::binary;
    }
    if (name == "clean_plate") {
        return KeyerType::clean_plate;
    }
    return KeyerType::linear;
}

}  // namespace

KeyerSettings keyer_settings_from(config::Table& t) {
    KeyerSettings s;
    s.type = keyer_type_from(t.choice("type", "linear", {"linear", "binary", "clean_plate"}));
    s.backing = t.colour("backing", s.backing);
    s.gain = static_cast<float>(t.number("gain", s.gain, 0.1, 10.0));
    s.black_clip = static_cast<float>(t.number("black_clip", s.black_clip, 0.0, 0.5));
    s.white_clip = static_cast<float>(t.number("white_clip", s.white_clip, 0.5, 1.0));
    s.spill = static_cast<float>(t.number("spill", s.spill, 0.0, 1.0));
    s.desaturation = static_cast<float>(t.number("desaturation", s.desaturation, 0.0, 1.0));
    s.threshold = static_cast<float>(t.number("threshold", s.threshold, 0.0, 1.0));
    s.shadow_floor = static_cast<float>(t.number("shadow_floor", s.shadow_floor, 0.0, 0.5));
    validate(s, [&](const char* key, const std::string& what) { t.fail(key, what); });
    const std::string plate = t.string("clean_plate", "");
    if (s.type == KeyerType::clean_plate && plate.empty()) {
        t.fail("clean_plate",
               "type = \"clean_plate\" needs the plate of the empty screen: clean_plate = \"plate.png\", captured "
               "with vsetd --config <this file> --capture-clean-plate plate.png");
    }
    if (s.type != KeyerType::clean_plate && !plate.empty()) {
        t.fail("clean_plate", "only the clean-plate keyer reads a plate: set type = \"clean_plate\" or remove it");
    }
    s.clean_plate = plate;
    t.finish();
    return s;
}

void validate_keyer_settings(const KeyerSettings& s) {
    validate(s, [](const char* key, const std::string& what) {
        throw std::invalid_argument(std::string("keyer ") + key + ": " + what);
    });
}

keying::Terms key_terms(const KeyerSettings& s, Matrix matrix) {
    const LumaCoefficients k = luma_coefficients(matrix);
    return keying::Terms{
        s.white_clip, 1.f / (s.white_clip - s.black_clip), s.spill, s.desaturation, k.kr, 1.f - k.kr - k.kb, k.kb};
}

LinearKeyer::LinearKeyer(const KeyerSettings& s, Matrix matrix) : settings_(s), backing_(s.backing) {
    validate_keyer_settings(s);
    screen_level_ = s.backing.g - std::max(s.backing.r, s.backing.b);
    gain_over_screen_ = s.gain / screen_level_;
    terms_ = key_terms(s, matrix);
}

void LinearKeyer::key_row(const float* rgb, int width, float* fg_premult, float* alpha) const {
    for (int i = 0; i < width; ++i) {
        alpha[i] = key(rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2], fg_premult[3 * i], fg_premult[3 * i + 1],
                       fg_premult[3 * i + 2]);
    }
}

void LinearKeyer::alpha_planar(const float* r, const float* g, const float* b, int width, float* alpha) const {
    int i = 0;
    for (; i + 4 <= width; i += 4) {
        cv::v_float32x4 fr, fg, fb;
        cv::v_store(alpha + i, key(cv::v_load(r + i), cv::v_load(g + i), cv::v_load(b + i), fr, fg, fb));
    }
    for (; i < width; ++i) {
        float fr, fg, fb;
        alpha[i] = key(r[i], g[i], b[i], fr, fg, fb);
    }
}

tracking::MatteFunction matte_function(std::shared_ptr<const LinearKeyer> keyer) {
    return [keyer = std::move(keyer)](const float* r, const float* g, const float* b, int n, float* alpha) {
        keyer->alpha_planar(r, g, b, n, alpha);
    };
}

}  // namespace vset::render
