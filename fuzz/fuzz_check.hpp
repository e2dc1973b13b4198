#pragma once
// What the fuzz targets share: a check that aborts (so libFuzzer reports the input as a crash
// and writes it out) with a message, also in builds with NDEBUG, unlike assert().

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <typeinfo>

namespace hydroarm::fuzz {

[[noreturn]] inline void fail(const std::string& what) {
  std::fprintf(stderr, "\n==== fuzz finding: %s\n", what.c_str());
  std::fflush(stderr);
  std::abort();
}

// An exception no caller is documented to expect: a finding (type and message reported).
[[noreturn]] inline void unexpected(const char* where, const std::exception& e) {
  fail(std::string(where) + " threw an undocumented " + typeid(e).name() + ": " + e.what());
}

}  // namespace hydroarm::fuzz

#define FUZZ_CHECK(cond, what)                                                                        \
  do {                                                                                                \
    if (!(cond)) ::hydroarm::fuzz::fail(std::string("check failed: " #cond " (" __FILE__ ":") +      \
                                        std::to_string(__LINE__) + "): " + (what));                  \
  } while (0)
