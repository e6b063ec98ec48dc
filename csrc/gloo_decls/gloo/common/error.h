// pdcast: <gloo/common/error.h> is included by ProcessGroupGloo.hpp; nothing from it is used.
#pragma once
