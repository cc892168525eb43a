// Runs an independent command-line tool (can-utils, ...) for cross-checks: its stdout, and
// whether it exited with status 0.
#pragma once

#include <cstdio>
#include <string>

namespace vset::test_support {

inline std::string run(const std::string& cmd, bool& ok) {
    std::string out;
    FILE* p = ::popen(cmd.c_str(), "r");
    ok = p != nullptr;
    if (!p) {
        return out;
    }
    char buf[4096];
    std::size_t n = 0;
    while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) {
        out.append(buf, n);
    }
    ok = ::pclose(p) == 0;
    return out;
}

inline bool have_tool(const char* name) {
    bool ok = false;
    (void)run(std::string("command -v ") + name + " >/dev/null 2>&1", ok);
    return ok;
}

}  // namespace vset::test_support
