// libFuzzer target: the glTF set loader (render/gltf_set.hpp load_gltf: tinygltf's parse, then
// vset's reading of meshes, accessors, materials and lights) on arbitrary .glb bytes.
//
// A broken file must be a std::runtime_error naming the file, and nothing else: no crash, no
// out-of-bounds read of an accessor (ASan), no undefined behaviour (UBSan). What it reads must
// hold the documented invariants: indices in range, three per triangle, one material per
// triangle, finite corners of every kept triangle.
#include <unistd.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <stdexcept>
#include <string>

#include "render/gltf_set.hpp"

namespace {

void check(bool ok) {
    if (!ok) {
        __builtin_trap();
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    // tinygltf reads files: one per process, rewritten for each input.
    static const std::string path = "/tmp/vset-gltf-fuzz-" + std::to_string(::getpid()) + ".glb";
    std::FILE* f = std::fopen(path.c_str(), "wb");
    if (f == nullptr) {
        return 0;
    }
    std::fwrite(data, 1, size, f);
    std::fclose(f);
    try {
        const vset::render::SetGeometry g = vset::render::load_gltf(path);
        check(g.indices.size() == 3 * g.triangle_count());
        check(g.normals.size() == g.positions.size());
        for (const std::uint32_t i : g.indices) {
            check(i < g.positions.size());
            // Kept triangles have finite corners (the others are skipped and counted).
            const auto& p = g.positions[i];
            check(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z));
        }
        for (const std::uint32_t m : g.triangle_material) {
            check(m < g.materials.size());
        }
    } catch (const std::runtime_error&) {
        // A located error: what a broken file must give.
    }
    return 0;
}
