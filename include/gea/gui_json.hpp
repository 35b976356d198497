// gea/gui_json.hpp: kept so that existing includes keep working; Android
// Control's JSON actions live in <gea/gui/android_control_json.hpp>.
#pragma once

#include "gea/gui/android_control_json.hpp"
