// Sweeps (issue 14): the spec's expansion, the member files, resume and import.
#include <gtest/gtest.h>

#include "sweep/spec.hpp"
