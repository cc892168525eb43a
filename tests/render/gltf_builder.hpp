// Writes small glTF 2.0 files for the polygonal set's tests: meshes, materials, nodes and
// KHR_lights_punctual lights, as .gltf + .bin or as .glb. Geometry is given in vset's world
// frame (Z up) and stored in the glTF frame (Y up) by the inverse of the documented map
// (world (X, Y, Z) = glTF (x, -z, y)), except where a test writes raw glTF values on purpose.
#pragma once

#include <cstdint>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include <glm/vec3.hpp>
#include <nlohmann/json.hpp>

namespace vset::render::testing {

inline glm::dvec3 gltf_from_world(const glm::dvec3& w) {
    return {w.x, w.z, -w.y};
}

class GltfBuilder {
public:
    GltfBuilder() {
        doc_["asset"] = {{"version", "2.0"}, {"generator", "vset tests"}};
        doc_["scene"] = 0;
        doc_["scenes"] = nlohmann::json::array({nlohmann::json{{"nodes", nlohmann::json::array()}}});
    }

    int material(const glm::dvec3& albedo, double metallic = 0.0, double roughness = 1.0) {
        return push("materials", {{"pbrMetallicRoughness",
                                   {{"baseColorFactor", {albedo.x, albedo.y, albedo.z, 1.0}},
                                    {"metallicFactor", metallic},
                                    {"roughnessFactor", roughness}}}});
    }

    // A mesh of raw glTF-frame positions and indices; material < 0: none.
    int raw_mesh(const std::vector<glm::dvec3>& gltf_positions, const std::vector<std::uint32_t>& indices,
                 int material) {
        std::vector<float> p;
        for (const glm::dvec3& v : gltf_positions) {
            p.insert(p.end(), {static_cast<float>(v.x), static_cast<float>(v.y), static_cast<float>(v.z)});
        }
        const int pos = accessor(bytes(p.data(), p.size() * sizeof(float)), 5126, gltf_positions.size(), "VEC3");
        const int idx = accessor(bytes(indices.data(), indices.size() * 4), 5125, indices.size(), "SCALAR");
        nlohmann::json prim = {{"attributes", {{"POSITION", pos}}}, {"indices", idx}, {"mode", 4}};
        if (material >= 0) {
            prim["material"] = material;
        }
        return push("meshes", {{"primitives", nlohmann::json::array({prim})}});
    }

    // The same with world-frame positions.
    int mesh(const std::vector<glm::dvec3>& world_positions, const std::vector<std::uint32_t>& indices, int material) {
        std::vector<glm::dvec3> g;
        for (const glm::dvec3& w : world_positions) {
            g.push_back(gltf_from_world(w));
        }
        return raw_mesh(g, indices, material);
    }

    // An axis-aligned box (world frame), outward faces.
    int box(const glm::dvec3& lo, const glm::dvec3& hi, int material) {
        std::vector<glm::dvec3> v;
        for (int i = 0; i < 8; ++i) {
            v.emplace_back((i & 1) ? hi.x : lo.x, (i & 2) ? hi.y : lo.y, (i & 4) ? hi.z : lo.z);
        }
        return mesh(v, {0, 2, 1, 1, 2, 3, 4, 5, 6, 5, 7, 6, 0, 1, 4, 1, 5, 4,
                        2, 6, 3, 3, 6, 7, 0, 4, 2, 2, 4, 6, 1, 3, 5, 3, 7, 5},
                    material);
    }

    // A horizontal square floor at z = 0 (world), `half` metres each way from the origin.
    int floor(double half, int material) {
        return mesh({{-half, -half, 0}, {half, -half, 0}, {half, half, 0}, {-half, half, 0}}, {0, 1, 2, 0, 2, 3},
                    material);
    }

    int light(const nlohmann::json& light) { return push_light(light); }
    int point_light(const glm::dvec3& colour, double intensity) {
        return push_light({{"type", "point"}, {"color", {colour.x, colour.y, colour.z}}, {"intensity", intensity}});
    }
    // A point light spread over a rectangle (vset_area_size), node-local X and Y.
    int area_light(const glm::dvec3& colour, double intensity, double width, double height) {
        return push_light({{"type", "point"},
                           {"color", {colour.x, colour.y, colour.z}},
                           {"intensity", intensity},
                           {"extras", {{"vset_area_size", {width, height}}}}});
    }

    // A node (raw JSON: translation, rotation, children, ...); `root` adds it to the scene.
    int node(nlohmann::json n, bool root = true) {
        const int i = push("nodes", std::move(n));
        if (root) {
            doc_["scenes"][0]["nodes"].push_back(i);
        }
        return i;
    }
    int mesh_node(int mesh) { return node({{"mesh", mesh}}); }
    // A light node at a world position; area lights face down (the node's local X, Y = world X, Y
    // once its local Z, glTF's, is turned to world up by the rotation -90 degrees about X).
    int light_node(int light, const glm::dvec3& world_position) {
        const glm::dvec3 t = gltf_from_world(world_position);
        return node({{"translation", {t.x, t.y, t.z}},
                     {"rotation", {-0.70710678118654752, 0.0, 0.0, 0.70710678118654752}},
                     {"extensions", {{"KHR_lights_punctual", {{"light", light}}}}}});
    }

    nlohmann::json& json() { return doc_; }

    // .gltf next to its .bin (named like the .gltf).
    void write_gltf(const std::string& path) {
        const std::string bin_name = stem(path) + ".bin";
        nlohmann::json d = doc_;
        if (!bin_.empty()) {
            d["buffers"] = nlohmann::json::array({{{"byteLength", bin_.size()}, {"uri", bin_name}}});
        }
        std::ofstream(path) << d.dump(1);
        std::ofstream(dir(path) + bin_name, std::ios::binary)
            .write(reinterpret_cast<const char*>(bin_.data()), static_cast<std::streamsize>(bin_.size()));
    }

    void write_glb(const std::string& path) {
        nlohmann::json d = doc_;
        d["buffers"] = nlohmann::json::array({{{"byteLength", bin_.size()}}});
        std::string text = d.dump();
        while (text.size() % 4 != 0) {
            text += ' ';
        }
        std::vector<std::uint8_t> bin = bin_;
        while (bin.size() % 4 != 0) {
            bin.push_back(0);
        }
        std::ofstream out(path, std::ios::binary);
        const auto u32 = [&](std::uint32_t v) { out.write(reinterpret_cast<const char*>(&v), 4); };
        u32(0x46546C67u);  // "glTF"
        u32(2);
        u32(static_cast<std::uint32_t>(12 + 8 + text.size() + 8 + bin.size()));
        u32(static_cast<std::uint32_t>(text.size()));
        u32(0x4E4F534Au);  // JSON
        out.write(text.data(), static_cast<std::streamsize>(text.size()));
        u32(static_cast<std::uint32_t>(bin.size()));
        u32(0x004E4942u);  // BIN
        out.write(reinterpret_cast<const char*>(bin.data()), static_cast<std::streamsize>(bin.size()));
    }

private:
    int push(const char* key, nlohmann::json value) {
        doc_[key].push_back(std::move(value));
        return static_cast<int>(doc_[key].size()) - 1;
    }
    int push_light(nlohmann::json light) {
        auto& lights = doc_["extensions"]["KHR_lights_punctual"]["lights"];
        lights.push_back(std::move(light));
        doc_["extensionsUsed"] = {"KHR_lights_punctual"};
        return static_cast<int>(lights.size()) - 1;
    }
    // Appends bytes to the buffer (4-aligned) and returns a buffer view.
    int bytes(const void* data, std::size_t n) {
        while (bin_.size() % 4 != 0) {
            bin_.push_back(0);
        }
        const std::size_t offset = bin_.size();
        bin_.resize(offset + n);
        std::memcpy(bin_.data() + offset, data, n);
        return push("bufferViews", {{"buffer", 0}, {"byteOffset", offset}, {"byteLength", n}});
    }
    int accessor(int view, int component, std::size_t count, const char* type) {
        return push("accessors",
                    {{"bufferView", view}, {"componentType", component}, {"count", count}, {"type", type}});
    }
    static std::string dir(const std::string& path) {
        const auto slash = path.find_last_of('/');
        return slash == std::string::npos ? "" : path.substr(0, slash + 1);
    }
    static std::string stem(const std::string& path) {
        std::string name = path.substr(dir(path).size());
        return name.substr(0, name.find_last_of('.'));
    }

    nlohmann::json doc_;
    std::vector<std::uint8_t> bin_;
};

// The checked-in example set (config/scenes/studio_set.gltf): a reflective floor, a desk and two
// pillars in front of the camera's home position, a warm point light and a 2 m x 1 m area light.
inline GltfBuilder studio_set() {
    GltfBuilder b;
    b.mesh_node(b.floor(8.0, b.material({0.45, 0.45, 0.5}, 0.4, 0.25)));                   // mirror share 0.3
    b.mesh_node(b.box({-1.0, 4.6, 0.0}, {1.0, 5.4, 0.75}, b.material({0.6, 0.35, 0.2})));  // the desk
    b.mesh_node(b.box({-3.2, 5.5, 0.0}, {-2.6, 6.1, 2.8}, b.material({0.2, 0.3, 0.7})));
    b.mesh_node(b.box({2.6, 5.5, 0.0}, {3.2, 6.1, 2.8}, b.material({0.7, 0.25, 0.25})));
    b.light_node(b.point_light({1.0, 0.85, 0.7}, 25.0), {2.0, 2.5, 3.5});
    b.light_node(b.area_light({0.9, 0.95, 1.0}, 40.0, 2.0, 1.0), {-0.5, 3.5, 3.2});
    return b;
}

}  // namespace vset::render::testing
