// A scratch folder of this test process's own under the system temp dir. ctest runs each test as
// a process and two at a time: a fixed name would let one test rewrite the files another reads.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <string>

namespace vset::test_support {

inline std::filesystem::path process_temp_dir(const std::string& tag) {
    const auto dir = std::filesystem::temp_directory_path() / (tag + "-" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    return dir;
}

}  // namespace vset::test_support
