#include "render/gltf_set.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>

#include <embree3/rtcore.h>
#include <tiny_gltf.h>
#include <glm/geometric.hpp>
#include <glm/gtc/matrix_inverse.hpp>
#include <glm/gtc/quaternion.hpp>
#include <glm/gtc/type_ptr.hpp>
#include <glm/mat3x3.hpp>
#include <glm/mat4x4.hpp>

#include "core/parallel.hpp"

namespace vset::render {

namespace {

constexpr double kPi = 3.14159265358979323846;

// The glTF frame into the world frame as a matrix: (x, y, z) -> (x, -z, y).
const glm::dmat4 kWorldFromGltf(glm::dvec4(1, 0, 0, 0), glm::dvec4(0, 0, 1, 0), glm::dvec4(0, -1, 0, 0),
                                glm::dvec4(0, 0, 0, 1));

class GltfReader {
public:
    GltfReader(const std::string& file, const tinygltf::Model& model) : file_(file), m_(model) {}

    [[noreturn]] void fail(const std::string& where, const std::string& what) const {
        throw std::runtime_error("glTF " + file_ + ": " + where + ": " + what);
    }

    // The bytes of an accessor's elements: element i at base + i * stride, `size` bytes each.
    struct View {
        const unsigned char* base = nullptr;
        std::size_t stride = 0;
        std::size_t count = 0;
        int component = 0;
    };
    View view(int index, int type, std::initializer_list<int> components, const std::string& where) const {
        if (index < 0 || static_cast<std::size_t>(index) >= m_.accessors.size()) {
            fail(where, "accessor " + std::to_string(index) + " does not exist");
        }
        const tinygltf::Accessor& a = m_.accessors[static_cast<std::size_t>(index)];
        const std::string at = where + " (accessors[" + std::to_string(index) + "])";
        if (a.type != type) {
            fail(at, "has the wrong element type");
        }
        if (std::find(components.begin(), components.end(), a.componentType) == components.end()) {
            fail(at, "has an unsupported component type " + std::to_string(a.componentType));
        }
        if (a.sparse.isSparse) {
            fail(at, "is sparse (not supported)");
        }
        if (a.bufferView < 0 || static_cast<std::size_t>(a.bufferView) >= m_.bufferViews.size()) {
            fail(at, "has no valid bufferView");
        }
        const tinygltf::BufferView& bv = m_.bufferViews[static_cast<std::size_t>(a.bufferView)];
        if (bv.buffer < 0 || static_cast<std::size_t>(bv.buffer) >= m_.buffers.size()) {
            fail(at, "its bufferView has no valid buffer");
        }
        const std::vector<unsigned char>& data = m_.buffers[static_cast<std::size_t>(bv.buffer)].data;
        const std::size_t size = static_cast<std::size_t>(tinygltf::GetComponentSizeInBytes(a.componentType)) *
                                 static_cast<std::size_t>(tinygltf::GetNumComponentsInType(a.type));
        View v;
        v.stride = bv.byteStride != 0 ? bv.byteStride : size;
        v.count = a.count;
        v.component = a.componentType;
        const std::size_t start = bv.byteOffset + a.byteOffset;
        const std::size_t end = a.count == 0 ? start : start + v.stride * (a.count - 1) + size;
        if (end > bv.byteOffset + bv.byteLength || end > data.size() || v.stride < size) {
            fail(at, "runs past the end of its buffer");
        }
        v.base = data.data() + start;
        return v;
    }

    std::vector<glm::dvec3> vec3s(int index, const std::string& where) const {
        const View v = view(index, TINYGLTF_TYPE_VEC3, {TINYGLTF_COMPONENT_TYPE_FLOAT}, where);
        std::vector<glm::dvec3> out(v.count);
        for (std::size_t i = 0; i < v.count; ++i) {
            float f[3];
            std::memcpy(f, v.base + i * v.stride, sizeof f);
            out[i] = glm::dvec3(f[0], f[1], f[2]);
        }
        return out;
    }

    std::vector<std::uint32_t> indices(int index, const std::string& where) const {
        const View v = view(index, TINYGLTF_TYPE_SCALAR,
                            {TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE, TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT,
                             TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT},
                            where);
        std::vector<std::uint32_t> out(v.count);
        for (std::size_t i = 0; i < v.count; ++i) {
            const unsigned char* p = v.base + i * v.stride;
            if (v.component == TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE) {
                out[i] = *p;
            } else if (v.component == TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT) {
                std::uint16_t s;
                std::memcpy(&s, p, sizeof s);
                out[i] = s;
            } else {
                std::memcpy(&out[i], p, sizeof out[i]);
            }
        }
        return out;
    }

    // The node's own transform (matrix, or T * R * S), glTF frame.
    glm::dmat4 local_transform(const tinygltf::Node& n, const std::string& where) const {
        if (!n.matrix.empty()) {
            if (n.matrix.size() != 16) {
                fail(where, "matrix needs 16 numbers");
            }
            return glm::make_mat4(n.matrix.data());  // column-major, as glTF stores it
        }
        glm::dmat4 t(1.0);
        if (!n.translation.empty()) {
            if (n.translation.size() != 3) {
                fail(where, "translation needs 3 numbers");
            }
            t[3] = glm::dvec4(n.translation[0], n.translation[1], n.translation[2], 1.0);
        }
        glm::dmat4 r(1.0);
        if (!n.rotation.empty()) {
            if (n.rotation.size() != 4) {
                fail(where, "rotation needs 4 numbers (x, y, z, w)");
            }
            const glm::dquat q(n.rotation[3], n.rotation[0], n.rotation[1], n.rotation[2]);  // glm: w first
            if (!(glm::length(q) > 0.0)) {
                fail(where, "rotation is not a rotation");
            }
            r = glm::mat4_cast(glm::normalize(q));
        }
        glm::dmat4 s(1.0);
        if (!n.scale.empty()) {
            if (n.scale.size() != 3) {
                fail(where, "scale needs 3 numbers");
            }
            s[0][0] = n.scale[0];
            s[1][1] = n.scale[1];
            s[2][2] = n.scale[2];
        }
        return t * r * s;
    }

    void add_primitive(const tinygltf::Primitive& p, const glm::dmat4& world, const std::string& where,
                       SetGeometry& g) const {
        if (p.mode != -1 && p.mode != TINYGLTF_MODE_TRIANGLES) {
            ++g.skipped_primitives;
            return;
        }
        const auto pos = p.attributes.find("POSITION");
        if (pos == p.attributes.end()) {
            fail(where, "has no POSITION");
        }
        const std::vector<glm::dvec3> positions = vec3s(pos->second, where + ".POSITION");
        std::vector<glm::dvec3> normals;
        if (const auto nrm = p.attributes.find("NORMAL"); nrm != p.attributes.end()) {
            normals = vec3s(nrm->second, where + ".NORMAL");
            if (normals.size() != positions.size()) {
                fail(where, "NORMAL and POSITION differ in count");
            }
        }
        std::vector<std::uint32_t> idx;
        if (p.indices >= 0) {
            idx = indices(p.indices, where + ".indices");
        } else {
            idx.resize(positions.size());
            for (std::size_t i = 0; i < idx.size(); ++i) {
                idx[i] = static_cast<std::uint32_t>(i);
            }
        }
        if (idx.size() % 3 != 0) {
            fail(where, "has " + std::to_string(idx.size()) + " indices, not a multiple of 3");
        }
        if (p.material >= static_cast<int>(m_.materials.size())) {
            fail(where, "material " + std::to_string(p.material) + " does not exist");
        }
        // The file's materials come first; the default one is the last.
        const auto material =
            p.material >= 0 ? static_cast<std::uint32_t>(p.material) : static_cast<std::uint32_t>(m_.materials.size());

        const auto first = static_cast<std::uint32_t>(g.positions.size());
        const glm::dmat3 normal_matrix = glm::inverseTranspose(glm::dmat3(world));
        for (std::size_t i = 0; i < positions.size(); ++i) {
            g.positions.emplace_back(glm::dvec3(world * glm::dvec4(positions[i], 1.0)));
            glm::dvec3 n(0.0);
            if (!normals.empty()) {
                n = normal_matrix * normals[i];
                const double len = glm::length(n);
                n = len > 0.0 && std::isfinite(len) ? n / len : glm::dvec3(0.0);
            }
            g.normals.emplace_back(n);
        }
        for (std::size_t t = 0; t < idx.size(); t += 3) {
            for (std::size_t k = 0; k < 3; ++k) {
                if (idx[t + k] >= positions.size()) {
                    fail(where, "index " + std::to_string(idx[t + k]) + " is past the " +
                                    std::to_string(positions.size()) + " vertices");
                }
            }
            const glm::dvec3 a = g.positions[first + idx[t]];
            const glm::dvec3 b = g.positions[first + idx[t + 1]];
            const glm::dvec3 c = g.positions[first + idx[t + 2]];
            const double area2 = glm::length(glm::cross(b - a, c - a));
            // Zero area (repeated or collinear corners) or garbage: nothing a ray can meet.
            if (!(area2 > 1e-12) || !std::isfinite(area2)) {
                ++g.degenerate_triangles;
                continue;
            }
            for (std::size_t k = 0; k < 3; ++k) {
                g.indices.push_back(first + idx[t + k]);
            }
            g.triangle_material.push_back(material);
        }
    }

    void add_light(int index, const glm::dmat4& world, const std::string& where, SetGeometry& g) const {
        if (index < 0 || static_cast<std::size_t>(index) >= m_.lights.size()) {
            fail(where, "KHR_lights_punctual light " + std::to_string(index) + " does not exist");
        }
        const tinygltf::Light& l = m_.lights[static_cast<std::size_t>(index)];
        const std::string at = "lights[" + std::to_string(index) + "]";
        SetLight s;
        if (l.type == "point") {
            s.kind = LightKind::point;
        } else if (l.type == "spot") {
            s.kind = LightKind::spot;
        } else if (l.type == "directional") {
            s.kind = LightKind::directional;
        } else {
            fail(at, "unknown light type \"" + l.type + "\"");
        }
        glm::dvec3 colour(1.0);
        if (!l.color.empty()) {
            if (l.color.size() != 3) {
                fail(at, "color needs 3 numbers");
            }
            colour = glm::dvec3(l.color[0], l.color[1], l.color[2]);
        }
        if (!(l.intensity >= 0.0) || !std::isfinite(l.intensity) ||
            !(glm::all(glm::greaterThanEqual(colour, glm::dvec3(0.0))))) {
            fail(at, "intensity and color must be finite and not negative");
        }
        s.intensity = glm::vec3(colour * l.intensity);
        s.position = glm::dvec3(world * glm::dvec4(0, 0, 0, 1));
        const glm::dvec3 dir(world * glm::dvec4(0, 0, -1, 0));  // lights point along their local -Z
        if (!(glm::length(dir) > 0.0)) {
            fail(where, "the transform collapses the light's direction");
        }
        s.direction = glm::normalize(dir);
        if (s.kind == LightKind::spot) {
            s.inner_cone = l.spot.innerConeAngle;
            s.outer_cone = l.spot.outerConeAngle;
            if (!(s.inner_cone >= 0.0 && s.inner_cone < s.outer_cone && s.outer_cone <= kPi / 2)) {
                fail(at, "spot cone angles need 0 <= innerConeAngle < outerConeAngle <= pi/2");
            }
        }
        if (l.extras.IsObject() && l.extras.Has("vset_area_size")) {
            const tinygltf::Value& size = l.extras.Get("vset_area_size");
            const auto number = [&](int i) {
                const tinygltf::Value& v = size.Get(i);
                const double d = v.IsNumber() ? v.GetNumberAsDouble() : -1.0;
                if (!(d >= 0.0) || !std::isfinite(d)) {
                    fail(at, "extras.vset_area_size needs two numbers >= 0 (width, height in metres)");
                }
                return d;
            };
            if (!size.IsArray() || size.ArrayLen() != 2 || s.kind == LightKind::directional) {
                fail(at, "extras.vset_area_size needs [width, height] on a point or spot light");
            }
            s.edge_u = glm::dvec3(world * glm::dvec4(number(0), 0, 0, 0));
            s.edge_v = glm::dvec3(world * glm::dvec4(0, number(1), 0, 0));
        }
        g.lights.push_back(s);
    }

    void add_node(int index, const glm::dmat4& parent, int depth, SetGeometry& g) const {
        const std::string where = "nodes[" + std::to_string(index) + "]";
        if (index < 0 || static_cast<std::size_t>(index) >= m_.nodes.size()) {
            fail(where, "does not exist");
        }
        if (depth > 64) {
            fail(where, "the node tree is deeper than 64 (a cycle?)");
        }
        const tinygltf::Node& n = m_.nodes[static_cast<std::size_t>(index)];
        const glm::dmat4 world = parent * local_transform(n, where);
        if (n.mesh >= 0) {
            if (static_cast<std::size_t>(n.mesh) >= m_.meshes.size()) {
                fail(where, "mesh " + std::to_string(n.mesh) + " does not exist");
            }
            const tinygltf::Mesh& mesh = m_.meshes[static_cast<std::size_t>(n.mesh)];
            for (std::size_t p = 0; p < mesh.primitives.size(); ++p) {
                add_primitive(mesh.primitives[p], world,
                              "meshes[" + std::to_string(n.mesh) + "].primitives[" + std::to_string(p) + "]", g);
            }
        }
        if (const auto ext = n.extensions.find("KHR_lights_punctual"); ext != n.extensions.end()) {
            const tinygltf::Value& light = ext->second.Get("light");
            if (!light.IsNumber()) {
                fail(where, "KHR_lights_punctual needs a light index");
            }
            add_light(light.GetNumberAsInt(), world, where, g);
        }
        for (int child : n.children) {
            add_node(child, world, depth + 1, g);
        }
    }

    SetGeometry read() const {
        SetGeometry g;
        for (std::size_t i = 0; i < m_.materials.size(); ++i) {
            const tinygltf::PbrMetallicRoughness& pbr = m_.materials[i].pbrMetallicRoughness;
            const std::string at = "materials[" + std::to_string(i) + "]";
            if (pbr.baseColorFactor.size() != 4) {
                fail(at, "baseColorFactor needs 4 numbers");
            }
            SetMaterial mat;
            mat.albedo = glm::vec3(glm::dvec3(pbr.baseColorFactor[0], pbr.baseColorFactor[1], pbr.baseColorFactor[2]));
            const double metallic = pbr.metallicFactor;
            const double roughness = pbr.roughnessFactor;
            if (!(metallic >= 0.0 && metallic <= 1.0 && roughness >= 0.0 && roughness <= 1.0) ||
                !glm::all(glm::greaterThanEqual(mat.albedo, glm::vec3(0.f)))) {
                fail(at, "factors must be in [0, 1]");
            }
            mat.reflectivity = static_cast<float>(metallic * (1.0 - roughness));
            g.materials.push_back(mat);
        }
        g.materials.push_back(SetMaterial{});  // for primitives without a material
        std::vector<int> roots;
        if (!m_.scenes.empty()) {
            const int scene = m_.defaultScene >= 0 ? m_.defaultScene : 0;
            if (static_cast<std::size_t>(scene) >= m_.scenes.size()) {
                fail("scene", std::to_string(scene) + " does not exist");
            }
            roots = m_.scenes[static_cast<std::size_t>(scene)].nodes;
        } else {
            // No scene: every node that is nobody's child.
            std::vector<bool> child(m_.nodes.size(), false);
            for (const tinygltf::Node& n : m_.nodes) {
                for (int c : n.children) {
                    if (c >= 0 && static_cast<std::size_t>(c) < child.size()) {
                        child[static_cast<std::size_t>(c)] = true;
                    }
                }
            }
            for (std::size_t i = 0; i < child.size(); ++i) {
                if (!child[i]) {
                    roots.push_back(static_cast<int>(i));
                }
            }
        }
        for (int root : roots) {
            add_node(root, kWorldFromGltf, 0, g);
        }
        return g;
    }

private:
    const std::string& file_;
    const tinygltf::Model& m_;
};

// Hash of (pixel, sample) into [0, 1) (PCG output permutation): deterministic jitter.
float jitter(std::uint32_t seed) {
    std::uint32_t s = seed * 747796405u + 2891336453u;
    s = ((s >> ((s >> 28u) + 4u)) ^ s) * 277803737u;
    s = (s >> 22u) ^ s;
    return static_cast<float>(s >> 8) * (1.f / 16777216.f);
}

// The largest divisor of n not above sqrt(n): n = u * v strata, as square as n allows.
int strata_of(int n) {
    int u = static_cast<int>(std::sqrt(static_cast<double>(n)));
    while (n % u != 0) {
        --u;
    }
    return u;
}

}  // namespace

glm::dvec3 world_from_gltf(const glm::dvec3& p) {
    return glm::dvec3(kWorldFromGltf * glm::dvec4(p, 0.0));
}

bool SetLight::is_area() const {
    return glm::length(edge_u) > 0.0 || glm::length(edge_v) > 0.0;
}

SetGeometry load_gltf(const std::string& path) {
    tinygltf::TinyGLTF loader;
    tinygltf::Model model;
    std::string err;
    std::string warn;
    const bool binary = path.size() >= 4 && path.compare(path.size() - 4, 4, ".glb") == 0;
    const bool ok = binary ? loader.LoadBinaryFromFile(&model, &err, &warn, path)
                           : loader.LoadASCIIFromFile(&model, &err, &warn, path);
    if (!ok) {
        throw std::runtime_error("glTF " + path + ": " + (err.empty() ? "cannot be read" : err));
    }
    return GltfReader(path, model).read();
}

std::string_view tone_map_name(ToneMap t) {
    switch (t) {
        case ToneMap::clamp:
            return "clamp";
        case ToneMap::reinhard:
            return "reinhard";
        case ToneMap::aces:
            return "aces";
    }
    return "unknown";
}

float tone_map(ToneMap t, float x) {
    x = std::max(x, 0.f);
    switch (t) {
        case ToneMap::clamp:
            return std::min(x, 1.f);
        case ToneMap::reinhard:
            return x / (1.f + x);
        case ToneMap::aces:
            return std::clamp(x * (2.51f * x + 0.03f) / (x * (2.43f * x + 0.59f) + 0.14f), 0.f, 1.f);
    }
    return x;
}

struct GltfSet::Embree {
    RTCDevice device = nullptr;
    RTCScene scene = nullptr;
    ~Embree() {
        if (scene != nullptr) {
            rtcReleaseScene(scene);
        }
        if (device != nullptr) {
            rtcReleaseDevice(device);
        }
    }
};

GltfSet::GltfSet(SetGeometry geometry, const GltfRenderSettings& settings)
    : geometry_(std::move(geometry)), settings_(settings), embree_(std::make_unique<Embree>()) {
    set_light_samples(settings.light_samples);
    set_indirect_samples(settings.indirect_samples);
    if (!(settings.exposure > 0.0) || !std::isfinite(settings.exposure)) {
        throw std::invalid_argument("gltf set: exposure must be positive");
    }
    embree_->device = rtcNewDevice(nullptr);
    if (embree_->device == nullptr) {
        throw std::runtime_error("gltf set: Embree device: error " +
                                 std::to_string(static_cast<int>(rtcGetDeviceError(nullptr))));
    }
    embree_->scene = rtcNewScene(embree_->device);
    // The set's size sets how far secondary rays start off a surface.
    double extent = 1.0;
    for (const glm::vec3& p : geometry_.positions) {
        extent = std::max({extent, std::abs(static_cast<double>(p.x)), std::abs(static_cast<double>(p.y)),
                           std::abs(static_cast<double>(p.z))});
    }
    epsilon_ = static_cast<float>(1e-5 * extent);
    if (geometry_.triangle_count() > 0) {
        RTCGeometry mesh = rtcNewGeometry(embree_->device, RTC_GEOMETRY_TYPE_TRIANGLE);
        // Embree's own buffers: it pads them for its wide loads.
        auto* vertices = static_cast<float*>(rtcSetNewGeometryBuffer(mesh, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                                     3 * sizeof(float), geometry_.positions.size()));
        auto* triangles = static_cast<std::uint32_t*>(rtcSetNewGeometryBuffer(
            mesh, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(std::uint32_t), geometry_.triangle_count()));
        if (vertices == nullptr || triangles == nullptr) {
            throw std::runtime_error("gltf set: Embree cannot allocate the mesh");
        }
        std::memcpy(vertices, geometry_.positions.data(), geometry_.positions.size() * sizeof(glm::vec3));
        std::memcpy(triangles, geometry_.indices.data(), geometry_.indices.size() * sizeof(std::uint32_t));
        rtcCommitGeometry(mesh);
        rtcAttachGeometry(embree_->scene, mesh);
        rtcReleaseGeometry(mesh);
    }
    rtcCommitScene(embree_->scene);
}

GltfSet::~GltfSet() = default;
GltfSet::GltfSet(GltfSet&&) noexcept = default;
GltfSet& GltfSet::operator=(GltfSet&&) noexcept = default;

void GltfSet::set_light_samples(int n) {
    if (n < 1 || n > 1024) {
        throw std::invalid_argument("gltf set: light_samples must be in 1..1024");
    }
    settings_.light_samples = n;
    strata_u_ = strata_of(n);
    strata_v_ = n / strata_u_;
}

void GltfSet::set_indirect_samples(int n) {
    if (n < 0 || n > 256) {
        throw std::invalid_argument("gltf set: indirect_samples must be in 0..256");
    }
    settings_.indirect_samples = n;
    indirect_u_ = n > 0 ? strata_of(n) : 0;
    indirect_v_ = n > 0 ? n / indirect_u_ : 0;
}

namespace {

struct Hit {
    float t = std::numeric_limits<float>::infinity();
    unsigned prim = RTC_INVALID_GEOMETRY_ID;
    float u = 0.f;
    float v = 0.f;
    glm::vec3 ng{0.f};
};

Hit intersect(RTCScene scene, const glm::vec3& o, const glm::vec3& d, float tnear) {
    RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    RTCRayHit rh{};
    rh.ray.org_x = o.x;
    rh.ray.org_y = o.y;
    rh.ray.org_z = o.z;
    rh.ray.dir_x = d.x;
    rh.ray.dir_y = d.y;
    rh.ray.dir_z = d.z;
    rh.ray.tnear = tnear;
    rh.ray.tfar = std::numeric_limits<float>::infinity();
    rh.ray.mask = 0xffffffffu;
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    rtcIntersect1(scene, &context, &rh);
    Hit h;
    if (rh.hit.geomID != RTC_INVALID_GEOMETRY_ID) {
        h.t = rh.ray.tfar;
        h.prim = rh.hit.primID;
        h.u = rh.hit.u;
        h.v = rh.hit.v;
        h.ng = glm::vec3(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z);
    }
    return h;
}

bool occluded(RTCScene scene, const glm::vec3& o, const glm::vec3& d, float tfar) {
    RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    RTCRay ray{};
    ray.org_x = o.x;
    ray.org_y = o.y;
    ray.org_z = o.z;
    ray.dir_x = d.x;
    ray.dir_y = d.y;
    ray.dir_z = d.z;
    ray.tnear = 0.f;
    ray.tfar = tfar;
    ray.mask = 0xffffffffu;
    rtcOccluded1(scene, &context, &ray);
    return ray.tfar < 0.f;  // Embree sets tfar to -inf on a hit
}

// KHR_lights_punctual's spot falloff: smooth between the outer and the inner cone.
float spot_factor(const SetLight& l, const glm::vec3& to_surface) {
    if (l.kind != LightKind::spot) {
        return 1.f;
    }
    const double cos_outer = std::cos(l.outer_cone);
    const double cos_inner = std::cos(l.inner_cone);
    const double cd = glm::dot(glm::dvec3(to_surface), l.direction);
    const double s = std::clamp((cd - cos_outer) / (cos_inner - cos_outer), 0.0, 1.0);
    return static_cast<float>(s * s);
}

}  // namespace

double GltfSet::hit_distance(const glm::dvec3& origin, const glm::dvec3& direction) const {
    return intersect(embree_->scene, glm::vec3(origin), glm::vec3(glm::normalize(direction)), 0.f).t;
}

namespace {

// Where a ray met the set: the point, its normals on the side the ray sees, and its material.
struct Surface {
    glm::vec3 p{0.f};
    glm::vec3 ng{0.f};     // geometric normal, unit
    glm::vec3 n{0.f};      // shading normal (interpolated vertex normals where the file has them), unit
    glm::vec3 start{0.f};  // where secondary rays leave from: just off the seen side
    const SetMaterial* material = nullptr;
};

Surface surface_at(const SetGeometry& g, const Hit& h, const glm::vec3& o, const glm::vec3& d, float epsilon) {
    Surface s;
    s.p = o + h.t * d;
    glm::vec3 ng = glm::normalize(h.ng);
    if (glm::dot(ng, d) > 0.f) {
        ng = -ng;  // the side the ray sees
    }
    const std::uint32_t* tri = g.indices.data() + 3 * static_cast<std::size_t>(h.prim);
    glm::vec3 n = (1.f - h.u - h.v) * g.normals[tri[0]] + h.u * g.normals[tri[1]] + h.v * g.normals[tri[2]];
    const float nl = glm::length(n);
    n = nl > 0.5f ? n / nl : ng;
    if (glm::dot(n, ng) < 0.f) {
        n = -n;
    }
    s.ng = ng;
    s.n = n;
    s.start = s.p + epsilon * ng;
    s.material = &g.materials[g.triangle_material[h.prim]];
    return s;
}

// `irradiance` plus what the lights give a surface point (shadow rays included); an area light by
// nu x nv stratified samples jittered from `seed`.
glm::vec3 direct_irradiance(RTCScene scene, const SetGeometry& g, const Surface& s, glm::vec3 irradiance,
                            std::uint32_t seed, int nu_area, int nv_area, float epsilon) {
    const glm::vec3& p = s.p;
    const glm::vec3& n = s.n;
    const glm::vec3& ng = s.ng;
    for (std::size_t li = 0; li < g.lights.size(); ++li) {
        const SetLight& l = g.lights[li];
        if (l.kind == LightKind::directional) {
            const glm::vec3 to_light = -glm::vec3(l.direction);
            const float c = glm::dot(n, to_light);
            if (c > 0.f && !occluded(scene, s.start, to_light, std::numeric_limits<float>::infinity())) {
                irradiance += l.intensity * c;
            }
            continue;
        }
        const bool area = l.is_area();
        const int nu = area ? nu_area : 1;
        const int nv = area ? nv_area : 1;
        const glm::vec3 share = l.intensity / static_cast<float>(nu * nv);
        const glm::vec3 centre(l.position);
        const glm::vec3 eu(l.edge_u);
        const glm::vec3 ev(l.edge_v);
        for (int a = 0; a < nu; ++a) {
            for (int b = 0; b < nv; ++b) {
                glm::vec3 lp = centre;
                if (area) {
                    const std::uint32_t js =
                        seed * 2654435761u + static_cast<std::uint32_t>(li * 8192 + a * nv + b) * 2u;
                    const float su = (static_cast<float>(a) + jitter(js)) / static_cast<float>(nu) - 0.5f;
                    const float sv = (static_cast<float>(b) + jitter(js + 1u)) / static_cast<float>(nv) - 0.5f;
                    lp += su * eu + sv * ev;
                }
                // The light as the surface point sees it; the shadow ray leaves from just off it.
                const glm::vec3 to_light = lp - p;
                const float d2 = glm::dot(to_light, to_light);
                const float dist = std::sqrt(d2);
                const glm::vec3 w = to_light / dist;
                const float c = glm::dot(n, w);
                if (!(c > 0.f) || glm::dot(ng, w) <= 0.f) {
                    continue;
                }
                const float spot = spot_factor(l, -w);
                if (spot <= 0.f || occluded(scene, s.start, w, dist * (1.f - 1e-4f) - epsilon)) {
                    continue;
                }
                irradiance += share * (c * spot / d2);
            }
        }
    }
    return irradiance;
}

// A unit vector of the hemisphere around unit `n`, cosine-weighted, from two numbers in [0, 1)
// (Malley: the unit disc lifted onto the hemisphere); the basis is Duff et al.'s.
glm::vec3 cosine_direction(const glm::vec3& n, float u1, float u2) {
    const float sign = std::copysign(1.f, n.z);
    const float a = -1.f / (sign + n.z);
    const float b = n.x * n.y * a;
    const glm::vec3 t(1.f + sign * n.x * n.x * a, sign * b, -sign * n.x);
    const glm::vec3 bt(b, sign + n.y * n.y * a, -n.y);
    const float r = std::sqrt(u1);
    const float phi = static_cast<float>(2.0 * kPi) * u2;
    return r * std::cos(phi) * t + r * std::sin(phi) * bt + std::sqrt(std::max(0.f, 1.f - u1)) * n;
}

// One bounce of diffuse interreflection: the irradiance / pi that a surface point gets from the
// direct light of the surfaces around it, by nu x nv stratified cosine-weighted rays (plain Monte
// Carlo; the thesis's irradiance cache is not done). Each surface met is shaded with one sample
// per area light and no mirror.
glm::vec3 indirect_radiance(RTCScene scene, const SetGeometry& g, const GltfRenderSettings& settings, int nu, int nv,
                            float epsilon, const Surface& s, std::uint32_t seed) {
    // The mean of the radiance seen along cosine-weighted rays is the hemisphere's irradiance / pi.
    glm::vec3 sum(0.f);
    for (int a = 0; a < nu; ++a) {
        for (int b = 0; b < nv; ++b) {
            const auto k = static_cast<std::uint32_t>(a * nv + b);
            // Its own streams: neither the direction's jitter nor the secondary's light sample
            // repeats the primary's area-light jitter.
            const std::uint32_t js = (seed * 2246822519u + k * 2u) ^ 0x27d4eb2fu;
            const float u1 = (static_cast<float>(a) + jitter(js)) / static_cast<float>(nu);
            const float u2 = (static_cast<float>(b) + jitter(js + 1u)) / static_cast<float>(nv);
            const glm::vec3 w = cosine_direction(s.n, u1, u2);
            if (glm::dot(w, s.ng) <= 0.f) {
                continue;  // below the surface (a shading normal off the geometric one)
            }
            const Hit h = intersect(scene, s.start, w, 0.f);
            if (h.prim == RTC_INVALID_GEOMETRY_ID) {
                continue;  // the sky is a backdrop, not a light (ambient stands for the light from outside)
            }
            const Surface q = surface_at(g, h, s.start, w, epsilon);
            const float mirror = settings.mirror ? q.material->reflectivity : 0.f;
            if (mirror >= 1.f) {
                continue;
            }
            const glm::vec3 e =
                direct_irradiance(scene, g, q, glm::vec3(0.f), seed * 3266489917u + k + 0x165667b1u, 1, 1, epsilon);
            sum += (1.f - mirror) * q.material->albedo * e;
        }
    }
    return sum * static_cast<float>(1.0 / (kPi * nu * nv));
}

}  // namespace

glm::vec3 GltfSet::radiance(const glm::dvec3& origin, const glm::dvec3& direction, std::uint32_t seed,
                            float* distance) const {
    glm::vec3 o(origin);
    glm::vec3 d(glm::normalize(direction));
    glm::vec3 out(0.f);
    float weight = 1.f;  // what is left of the pixel for the surface seen along the current ray
    // The primary surface, then at most one mirror bounce.
    for (int bounce = 0; bounce < 2; ++bounce) {
        const Hit h = intersect(embree_->scene, o, d, 0.f);
        if (bounce == 0 && distance != nullptr) {
            *distance = h.t;
        }
        if (h.prim == RTC_INVALID_GEOMETRY_ID) {
            return out + weight * settings_.sky;
        }
        const Surface s = surface_at(geometry_, h, o, d, epsilon_);
        const SetMaterial& mat = *s.material;
        // Ambient radiance * albedo after / pi, then the lights.
        const glm::vec3 irradiance =
            direct_irradiance(embree_->scene, geometry_, s, settings_.ambient * static_cast<float>(kPi), seed,
                              strata_u_, strata_v_, epsilon_);
        glm::vec3 diffuse = mat.albedo * irradiance * static_cast<float>(1.0 / kPi);
        const float mirror = settings_.mirror && bounce == 0 ? mat.reflectivity : 0.f;
        if (bounce == 0 && indirect_u_ > 0 && mirror < 1.f && mat.albedo != glm::vec3(0.f)) {
            diffuse += mat.albedo * indirect_radiance(embree_->scene, geometry_, settings_, indirect_u_, indirect_v_,
                                                      epsilon_, s, seed);
        }
        out += weight * (1.f - mirror) * diffuse;
        if (mirror <= 0.f) {
            return out;
        }
        weight *= mirror;
        d = d - 2.f * glm::dot(d, s.n) * s.n;
        o = s.start;
    }
    return out;
}

FieldRays::FieldRays(const tracking::CameraState& camera, const VideoFormat& format, int field_parity) {
    if (format.width <= 0 || format.height <= 0) {
        throw std::invalid_argument("gltf set render: empty video format");
    }
    if (!(camera.hfov > 0.0 && camera.hfov < kPi)) {
        throw std::invalid_argument("gltf set render: hfov must be in (0, 180) degrees");
    }
    k = tracking::Intrinsics::from_hfov(camera.hfov, format.width, format.height, format.pixel_aspect.value());
    interlaced = format.interlaced();
    parity = interlaced ? (field_parity != 0 ? 1 : 0) : 0;
    width = format.width;
    rows = format.field_height();
    eye = camera.pose.position;
    orientation = glm::normalize(camera.pose.orientation);
    rot = glm::mat3_cast(orientation);
}

glm::dvec3 FieldRays::direction(int col, int row) const {
    // rot * (cx, 1, cz), as the panorama casts its rays.
    const double v = interlaced ? 2.0 * row + parity + 0.5 : row + 0.5;
    const double cz = -(v - k.cy) / k.fy;
    const double cx = (col + 0.5 - k.cx) / k.fx;
    return rot[0] * cx + rot[1] + rot[2] * cz;
}

std::uint32_t FieldRays::seed(int col, int row) const {
    return static_cast<std::uint32_t>(row) * static_cast<std::uint32_t>(width) + static_cast<std::uint32_t>(col);
}

glm::vec3 GltfSet::display(const glm::vec3& radiance) const {
    const auto e = static_cast<float>(settings_.exposure);
    return {tone_map(settings_.tone, e * radiance.r), tone_map(settings_.tone, e * radiance.g),
            tone_map(settings_.tone, e * radiance.b)};
}

void GltfSet::render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out,
                            cv::Mat* depth) const {
    const FieldRays rays(camera, format, parity);
    const int width = rays.width;
    out.create(rays.rows, 3 * width, CV_32FC1);
    if (depth != nullptr) {
        depth->create(rays.rows, width, CV_32FC1);
    }
    vset::parallel_for(cv::Range(0, rays.rows), [&](const cv::Range& range) {
        for (int r = range.start; r < range.end; ++r) {
            float* red = out.ptr<float>(r);
            float* green = red + width;
            float* blue = green + width;
            float* z = depth != nullptr ? depth->ptr<float>(r) : nullptr;
            for (int c = 0; c < width; ++c) {
                const glm::dvec3 d = rays.direction(c, r);
                float t = 0.f;
                const glm::vec3 l = display(radiance(rays.eye, d, rays.seed(c, r), &t));
                red[c] = l.r;
                green[c] = l.g;
                blue[c] = l.b;
                if (z != nullptr) {
                    // t runs along the unit ray; the direction's forward component is 1, so the
                    // depth along the optical axis is t / |d| (infinity stays infinity).
                    z[c] = static_cast<float>(t / glm::length(d));
                }
            }
        }
    });
}

}  // namespace vset::render
