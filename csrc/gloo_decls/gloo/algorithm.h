// pdcast: names that c10d's ProcessGroupGloo.hpp expects from <gloo/algorithm.h> (none used).
#pragma once
#include "gloo/context.h"
