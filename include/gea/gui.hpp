// gea/gui.hpp: phone-UI actions as GEA speaks them (Android Control).
//
// The umbrella of gea/gui/: every header of the folder that needs no optional
// library. Include one of them alone to compile only that part:
//   gea/gui/android_control_json.hpp  Android Control's raw JSON actions <-> gea::UiAction
//   gea/gui/step_metric.hpp           Android Control's per-step accuracy
//   gea/gui/tap_grid.hpp              the screen cut into patches, the way GEA names a tap
//   gea/gui/ui_action.hpp             phone-UI actions as GEA speaks them
#pragma once

#include "gea/gui/android_control_json.hpp"
#include "gea/gui/step_metric.hpp"
#include "gea/gui/tap_grid.hpp"
#include "gea/gui/ui_action.hpp"
