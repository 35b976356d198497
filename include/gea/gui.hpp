// gea/gui.hpp: phone-UI actions as GEA speaks them (Android Control); kept as
// the umbrella of gea/gui/:
//   gea/gui/tap_grid.hpp     the screen cut into 50 x 50 patches (TapGrid, Patch)
//   gea/gui/ui_action.hpp    UiAction and its one-line text grammar
//   gea/gui/step_metric.hpp  Android Control's per-step accuracy
// JSON (Android Control's raw actions) lives in <gea/gui_json.hpp>.
#pragma once

#include "gea/gui/step_metric.hpp"
#include "gea/gui/tap_grid.hpp"
#include "gea/gui/ui_action.hpp"
