// Polygonal set: a glTF 2.0 scene (.gltf + .bin, or .glb; read with tinygltf) ray traced with
// Embree for the tracked camera.
//
// Frames. glTF is right-handed, Y up, +Z toward the viewer of an asset (a glTF camera looks
// along -Z); vset's world is right-handed, Z up, Y forward (tracking/camera.hpp). A glTF point
// (x, y, z) is the world point (x, -z, y): up stays up and the glTF's -Z (its "forward") becomes
// +Y. Node transforms (matrix or TRS) are composed down the node tree in the glTF frame, then
// mapped. Units: metres both sides.
//
// What is read:
//   meshes     TRIANGLES primitives (other modes are skipped and counted): POSITION (VEC3 float),
//              NORMAL (optional, else the face normal), indices (optional; u8, u16, u32).
//              Degenerate triangles (zero area, non-finite corners) are skipped and counted.
//   materials  pbrMetallicRoughness.baseColorFactor (the linear albedo), metallicFactor and
//              roughnessFactor: the mirror share of a surface is metallic * (1 - roughness)
//              (0 for a plain diffuse surface, 1 for a perfect mirror). Textures are not read.
//   lights     KHR_lights_punctual point, spot (cone falloff of the extension) and directional
//              lights on the nodes of the scene; intensity in candela (lux for directional)
//              times the light's linear colour.
//   area       vset's convention: a point or spot light whose `extras` hold
//              "vset_area_size": [width, height] (metres) is a rectangle of that size centred
//              on the node, spanned by the node's local X (width) and Y (height) axes. The
//              rectangle is the point light spread uniformly over its area (each point of it
//              emits I / area per unit area, isotropically, with the spot's cone if any), so
//              the light's total output does not depend on its size and a zero-size light is
//              exactly the point light.
// Any problem in the file is a std::runtime_error naming the file and the glTF object
// ("meshes[1].primitives[0]: ...").
//
// Shading (radiance before exposure, linear RGB): Lambert, albedo / pi * sum over lights of
// I cos(theta) / d^2 * visible (occlusion rays; an area light by N stratified, jittered samples
// on its rectangle: soft shadows, N is the quality knob) plus ambient * albedo; a surface with a
// mirror share m shows (1 - m) * its own shading + m * the mirror ray's (one bounce, the mirrored
// surface without a further mirror); a ray that meets nothing sees `sky`. Optional one-bounce
// diffuse interreflection (indirect_samples > 0): from the surface a view ray meets first,
// N stratified cosine-weighted rays (jittered from the pixel's seed); each surface they meet is
// shaded with its direct light (one sample per area light, its own shadow rays, no mirror, no
// ambient) and the mean times the albedo is added to the diffuse shading; rays that meet nothing
// add nothing (the sky is a backdrop; `ambient` stands for light from outside the set). Plain
// Monte Carlo, noisy at few samples: the thesis's irradiance cache is not done. The picture is then
// exposed and tone mapped (tone_map) into the linear RGB rows the compositor composites over
// (the transfer encode happens at the end of the pipeline, as for the panorama).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <glm/gtc/quaternion.hpp>
#include <glm/mat3x3.hpp>
#include <glm/vec3.hpp>
#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

// A glTF point or direction in the world frame (see above): (x, y, z) -> (x, -z, y).
glm::dvec3 world_from_gltf(const glm::dvec3& p);

struct SetMaterial {
    glm::vec3 albedo{1.f};   // baseColorFactor (rgb), linear
    float reflectivity = 0;  // the mirror share: metallic * (1 - roughness)
};

enum class LightKind : std::uint8_t { point, spot, directional };

struct SetLight {
    LightKind kind = LightKind::point;
    glm::dvec3 position{0.0};              // world; unused for directional
    glm::dvec3 direction{0.0, 0.0, -1.0};  // world unit vector the light points along (spot, directional)
    glm::vec3 intensity{1.f};              // colour * intensity: candela (lux for directional)
    double inner_cone = 0.0;               // spot cone angles, radians (KHR_lights_punctual)
    double outer_cone = 0.7853981633974483;
    // An area light's rectangle (centred on `position`): its two edges, world; zero for a point.
    glm::dvec3 edge_u{0.0};
    glm::dvec3 edge_v{0.0};
    bool is_area() const;
};

struct SetGeometry {
    std::vector<glm::vec3> positions;              // world
    std::vector<glm::vec3> normals;                // one per position, world, unit; zero where the file has none
    std::vector<std::uint32_t> indices;            // three per triangle
    std::vector<std::uint32_t> triangle_material;  // per triangle, into `materials`
    std::vector<SetMaterial> materials;            // the file's, then the default (white, diffuse)
    std::vector<SetLight> lights;
    int degenerate_triangles = 0;  // skipped: zero area or non-finite corners
    int skipped_primitives = 0;    // not TRIANGLES (points, lines, strips, fans)
    std::size_t triangle_count() const { return triangle_material.size(); }
};

// Reads a .gltf (with its .bin) or a .glb. Throws std::runtime_error naming the file and object.
SetGeometry load_gltf(const std::string& path);

enum class ToneMap : std::uint8_t {
    clamp,     // min(x, 1): the exposed radiance as it is
    reinhard,  // x / (1 + x)
    aces,      // Narkowicz's fit of the ACES filmic curve: x (2.51 x + 0.03) / (x (2.43 x + 0.59) + 0.14), in [0, 1]
};
std::string_view tone_map_name(ToneMap t);
// The operator on one exposed linear value (exposure already applied); the result is in [0, 1].
float tone_map(ToneMap t, float exposed);

struct GltfRenderSettings {
    int light_samples = 16;    // per area light and pixel, 1..1024 (stratified on a grid)
    int indirect_samples = 0;  // diffuse interreflection rays per pixel, 0 (off)..256 (stratified)
    bool mirror = true;        // the mirror bounce of reflective surfaces
    double exposure = 1.0;     // scale of the radiance before tone mapping
    ToneMap tone = ToneMap::aces;
    glm::vec3 ambient{0.f};  // constant light every surface gets (times its albedo)
    glm::vec3 sky{0.f};      // what a ray that meets nothing sees (radiance)
};

// The view rays of one field, the panorama's pinhole: tracking::Intrinsics::from_hfov, pixel
// (col, row) of field parity p through frame coordinates (col + 0.5, 2 row + p + 0.5) (row + 0.5
// for progressive formats). Throws std::invalid_argument for an empty format or hfov outside (0, pi).
struct FieldRays {
    FieldRays() = default;
    FieldRays(const tracking::CameraState& camera, const VideoFormat& format, int parity);
    glm::dvec3 direction(int col, int row) const;  // world, not normalised
    std::uint32_t seed(int col, int row) const;    // the pixel's jitter seed: its index in the field
    tracking::Intrinsics k;
    glm::dvec3 eye{0.0};
    glm::dquat orientation{1.0, 0.0, 0.0, 0.0};
    glm::dmat3 rot{1.0};
    bool interlaced = false;
    int parity = 0;
    int width = 0;
    int rows = 0;
};

// The ray-traced set. Builds the Embree device and scene once; render() traces one field.
class GltfSet {
public:
    GltfSet(SetGeometry geometry, const GltfRenderSettings& settings);
    ~GltfSet();
    GltfSet(GltfSet&&) noexcept;
    GltfSet& operator=(GltfSet&&) noexcept;
    GltfSet(const GltfSet&) = delete;
    GltfSet& operator=(const GltfSet&) = delete;

    // Fills `out` with the view of `camera` for field `parity`, row-planar like
    // Panorama::render_planar: CV_32FC1, format.field_height() rows of 3 * width floats (all R,
    // then all G, then all B), exposed and tone mapped linear light. Same pinhole as the
    // panorama (tracking::Intrinsics::from_hfov, field row r of parity p at frame row 2r + p).
    // Allocates only when `out` changes size. With `depth`: each pixel's camera-space depth
    // (Background::depth_row: metres along the optical axis, +infinity where no surface),
    // CV_32FC1 of field rows x width.
    void render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out,
                       cv::Mat* depth = nullptr) const;

    // The radiance (before exposure and tone mapping) seen along one ray; `seed` picks the
    // jitter of the area-light samples (render_planar uses the pixel index). `distance`, when
    // given, receives the distance to the surface the ray meets first (infinity: none).
    glm::vec3 radiance(const glm::dvec3& origin, const glm::dvec3& direction, std::uint32_t seed,
                       float* distance = nullptr) const;
    // What a pixel shows of a radiance: exposed and tone mapped.
    glm::vec3 display(const glm::vec3& radiance) const;
    // Distance to the first surface along a ray (infinity when none).
    double hit_distance(const glm::dvec3& origin, const glm::dvec3& direction) const;

    const SetGeometry& geometry() const { return geometry_; }
    const GltfRenderSettings& settings() const { return settings_; }
    void set_light_samples(int n);     // 1..1024
    void set_indirect_samples(int n);  // 0..256
    void set_mirror(bool on) { settings_.mirror = on; }

private:
    struct Embree;
    SetGeometry geometry_;
    GltfRenderSettings settings_;
    int strata_u_ = 4;  // light_samples = strata_u_ * strata_v_
    int strata_v_ = 4;
    int indirect_u_ = 0;  // indirect_samples = indirect_u_ * indirect_v_ (0: off)
    int indirect_v_ = 0;
    float epsilon_ = 1e-4f;  // ray offset off surfaces, from the set's size
    std::unique_ptr<Embree> embree_;
};

}  // namespace vset::render
