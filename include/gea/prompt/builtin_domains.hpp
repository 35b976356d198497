// gea/prompt/builtin_domains.hpp: gea's default domain table for GEA's domains
// (data/domains.json) compiled in, for programs that should need no file at run
// time. The prompt strings (agent, actions, simulator, camera) are gea's
// defaults written from the paper's facts, not GEA's text (the paper does not
// print them). Generated from
// data/domains.json by tools/gen_builtin_domains.py: edit the JSON and rerun
// the script rather than editing this file.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "gea/prompt/domain_table.hpp"

namespace gea {
namespace detail {

inline Domain builtin_domain(const char* name, const char* agent, const char* actions,
                             const char* simulator, const char* camera, ActionKind kind,
                             std::int32_t dim, const char* embodiment,
                             std::vector<std::string> words, ImageSize observation,
                             PromptFields fields) {
  Domain d;
  d.name = name;
  d.agent = agent;
  d.actions = actions;
  d.simulator = simulator;
  d.camera = camera;
  d.action_kind = kind;
  d.action_dim = dim;
  d.embodiment = embodiment;
  d.action_words = std::move(words);
  d.observation = observation;
  d.fields = std::move(fields);
  return d;
}

}  // namespace detail

/// gea's default table of GEA's domains (data/domains.json); built on first use.
inline const DomainTable& builtin_domains() {
  static const DomainTable table(std::vector<Domain>{
      detail::builtin_domain(
          "meta_world",
          "a Sawyer robot arm with a two-finger gripper",
          "4 values: end-effector delta x, y, z and gripper effort, each in [-1, 1]",
          "Meta-World (MuJoCo)",
          "fixed corner3 camera viewing the table from a corner",
          ActionKind::continuous,
          4,
          "sawyer",
          {},
          ImageSize{0, 0},
          {}),
      detail::builtin_domain(
          "calvin",
          "a Franka Emika Panda robot arm with a parallel gripper",
          "7 values: relative end-effector position x, y, z, relative euler angles x, y, z, "
          "gripper (+1 open, -1 close)",
          "CALVIN (PyBullet)",
          "fixed 200x200 RGB camera looking at the desk; no gripper camera, no proprioception",
          ActionKind::continuous,
          7,
          "franka",
          {},
          ImageSize{200, 200},
          {}),
      detail::builtin_domain(
          "maniskill",
          "an xMate3 robot arm with a Robotiq gripper",
          "8 values: 7 arm joint velocities and gripper",
          "ManiSkill (SAPIEN)",
          "third-person RGB camera facing the robot",
          ActionKind::continuous,
          8,
          "xmate3_robotiq",
          {},
          ImageSize{0, 0},
          {}),
      detail::builtin_domain(
          "habitat_pick",
          "a Fetch mobile manipulator with a 7-joint arm, a gripper and a wheeled base",
          "10 values: 7 arm joint controls, gripper, base linear and angular velocity",
          "Habitat 2.0",
          "head-mounted RGB camera",
          ActionKind::continuous,
          10,
          "fetch",
          {},
          ImageSize{0, 0},
          {}),
      detail::builtin_domain(
          "habitat_place",
          "a Fetch mobile manipulator with a 7-joint arm, a gripper and a wheeled base",
          "10 values: 7 arm joint controls, gripper, base linear and angular velocity",
          "Habitat 2.0",
          "head-mounted RGB camera",
          ActionKind::continuous,
          10,
          "fetch",
          {},
          ImageSize{0, 0},
          {}),
      detail::builtin_domain(
          "habitat_nav",
          "a Fetch mobile robot driving its wheeled base",
          "2 values: base linear and angular velocity",
          "Habitat 2.0",
          "head-mounted RGB camera",
          ActionKind::continuous,
          2,
          "fetch_base",
          {},
          ImageSize{0, 0},
          {}),
      detail::builtin_domain(
          "babyai",
          "a red triangle agent in a 2D grid world",
          "one of: left, right, forward, pickup, drop, toggle, done",
          "BabyAI (MiniGrid)",
          "336x336 top-down view of the whole grid",
          ActionKind::discrete,
          0,
          "",
          {"left", "right", "forward", "pickup", "drop", "toggle", "done"},
          ImageSize{336, 336},
          {}),
      detail::builtin_domain(
          "langr",
          "a Fetch mobile manipulator that runs high-level skills",
          "one of 70 skills: nav <receptacle>, pick <object>, place <receptacle>, open or close "
          "the fridge or drawers 4 to 7",
          "Habitat 2.0 (ReplicaCAD apartment)",
          "336x336 head-mounted RGB camera",
          ActionKind::discrete,
          0,
          "",
          {"nav chair", "nav table 1", "nav table 2", "nav tv stand", "nav sink",
           "nav right counter", "nav left counter", "nav sofa", "nav fridge", "nav left drawer",
           "nav right drawer", "nav fridge door", "nav drawer 4", "nav drawer 5", "nav drawer 6",
           "nav drawer 7", "pick ball", "pick clamp", "pick hammer", "pick screwdriver",
           "pick padlock", "pick scissors", "pick block", "pick drill", "pick spatula",
           "pick knife", "pick spoon", "pick plate", "pick sponge", "pick cleanser", "pick plum",
           "pick pear", "pick peach", "pick apple", "pick lemon", "pick can", "pick box",
           "pick banana", "pick strawberry", "pick lego", "pick rubiks cube", "pick book",
           "pick bowl", "pick cup", "pick mug", "pick orange", "pick lid", "pick toy airplane",
           "pick wrench", "place chair", "place table 1", "place table 2", "place tv stand",
           "place sink", "place right counter", "place left counter", "place sofa", "place fridge",
           "place left drawer", "place right drawer", "open fridge", "close fridge",
           "open drawer 4", "open drawer 5", "open drawer 6", "open drawer 7", "close drawer 4",
           "close drawer 5", "close drawer 6", "close drawer 7"},
          ImageSize{336, 336},
          {}),
      detail::builtin_domain(
          "procgen",
          "a player in a procedurally generated 2D arcade game",
          "one of 15 moves: left_down, left, left_up, down, noop, up, right_down, right, "
          "right_up and the keys d, a, w, s, q, e",
          "Procgen",
          "64x64 view of the game screen",
          ActionKind::discrete,
          0,
          "",
          {"left_down", "left", "left_up", "down", "noop", "up", "right_down", "right", "right_up",
           "d", "a", "w", "s", "q", "e"},
          ImageSize{64, 64},
          {}),
      detail::builtin_domain(
          "atari",
          "a player of an Atari 2600 game",
          "one of 18 joystick moves: noop, fire, up, right, left, down, upright, upleft, "
          "downright, downleft, upfire, rightfire, leftfire, downfire, uprightfire, upleftfire, "
          "downrightfire, downleftfire",
          "Arcade Learning Environment",
          "full game screen, 160 wide by 210 high",
          ActionKind::discrete,
          0,
          "",
          {"noop", "fire", "up", "right", "left", "down", "upright", "upleft", "downright",
           "downleft", "upfire", "rightfire", "leftfire", "downfire", "uprightfire", "upleftfire",
           "downrightfire", "downleftfire"},
          ImageSize{160, 210},
          {}),
      detail::builtin_domain(
          "android_control",
          "an assistant operating an Android phone",
          "click <column> <row>, long_press <column> <row>, scroll <up|down|left|right>, "
          "open_app <app name>, input_text <text>, navigate_home, navigate_back or wait; a tap "
          "is a cell of a 50x50 grid over the screen",
          "a real Android phone (Android Control recordings)",
          "screenshot of the 1080x1920 phone screen, resized to a square",
          ActionKind::mixed,
          0,
          "",
          {"click", "long_press", "scroll", "open_app", "input_text", "navigate_home",
           "navigate_back", "wait"},
          ImageSize{1080, 1920},
          {}),
      detail::builtin_domain(
          "openx",
          "a real robot arm with a gripper",
          "7 values: end-effector delta x, y, z, delta roll, pitch, yaw, gripper",
          "real world (Open X-Embodiment)",
          "third-person RGB camera",
          ActionKind::continuous,
          7,
          "openx",
          {},
          ImageSize{0, 0},
          {}),
      detail::builtin_domain(
          "openx/fractal",
          "an Everyday Robots mobile manipulator with one arm and a gripper (RT-1 data)",
          "13 values: end-effector delta x, y, z, delta roll, pitch, yaw, gripper, base delta x, "
          "y, base rotation, 3 episode-termination flags",
          "real world (Open X-Embodiment)",
          "320x256 head-mounted RGB camera",
          ActionKind::continuous,
          13,
          "google_robot",
          {},
          ImageSize{320, 256},
          {}),
      detail::builtin_domain(
          "openx/kuka",
          "a KUKA iiwa robot arm with a gripper picking from a bin (QT-Opt data)",
          "13 values: end-effector delta x, y, z, delta roll, pitch, yaw, gripper, base delta x, "
          "y, base rotation, 3 episode-termination flags",
          "real world (Open X-Embodiment)",
          "640x512 over-the-shoulder RGB camera above the bin",
          ActionKind::continuous,
          13,
          "kuka_iiwa",
          {},
          ImageSize{640, 512},
          {}),
      detail::builtin_domain(
          "openx/bridge",
          "a WidowX 250 robot arm with a gripper in a toy kitchen",
          "7 values: end-effector delta x, y, z, delta roll, pitch, yaw, gripper",
          "real world (Open X-Embodiment)",
          "256x256 fixed over-the-shoulder RGB camera",
          ActionKind::continuous,
          7,
          "widowx",
          {},
          ImageSize{256, 256},
          {}),
      detail::builtin_domain(
          "openx/spoc",
          "a Stretch RE-1 mobile manipulator in simulated houses",
          "9 values: base, arm, wrist and gripper commands",
          "AI2-THOR (ProcTHOR houses)",
          "navigation and manipulation RGB cameras",
          ActionKind::continuous,
          9,
          "stretch",
          {},
          ImageSize{0, 0},
          {}),
  });
  return table;
}

}  // namespace gea
