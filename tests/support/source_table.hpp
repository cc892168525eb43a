// The one [[source]] table of a test's config document (a test failure when there is not exactly one).
#pragma once

#include <gtest/gtest.h>

#include <memory>

#include "config/reader.hpp"

namespace vset::test_support {

inline config::Table source_table(const std::shared_ptr<config::Document>& doc) {
    auto sources = doc->root().tables("source");
    EXPECT_EQ(sources.size(), 1u);
    return sources.at(0);
}

}  // namespace vset::test_support
