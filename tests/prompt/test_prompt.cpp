#include <catch2/catch.hpp>

#include <gea/tokenizer/action.hpp>
#include <gea/prompt/builtin_domains.hpp>
#include <gea/prompt/prompt.hpp>
#include <string>

#include "gea_test.hpp"

using Catch::Contains;

namespace {

struct Expected {
  const char* domain;
  const char* instruction;
  const char* raw;
  const char* chatml;
};

// Written out by hand from data/domains.json: a change of wording or of
// rendering shows here.
const Expected expected[] = {
    {"meta_world", "push the button",
     "User:\n"
     "Agent: a Sawyer robot arm with a two-finger gripper.\n"
     "Actions: 4 values: end-effector delta x, y, z and gripper effort, each in [-1, 1]\n"
     "Simulator: Meta-World (MuJoCo)\n"
     "Camera: fixed corner3 camera viewing the table from a corner\n"
     "Instruction: push the button\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: a Sawyer robot arm with a two-finger gripper.\n"
     "Actions: 4 values: end-effector delta x, y, z and gripper effort, each in [-1, 1]\n"
     "Simulator: Meta-World (MuJoCo)\n"
     "Camera: fixed corner3 camera viewing the table from a corner\n"
     "Instruction: push the button<|im_end|>\n"
     "<|im_start|>assistant\n"},
    {"calvin", "open the drawer",
     "User:\n"
     "Agent: a Franka Emika Panda robot arm with a parallel gripper.\n"
     "Actions: 7 values: relative end-effector position x, y, z, relative euler angles x, y, z, "
     "gripper (+1 open, -1 close)\n"
     "Simulator: CALVIN (PyBullet)\n"
     "Camera: fixed 200x200 RGB camera looking at the desk; no gripper camera, no proprioception\n"
     "Instruction: open the drawer\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: a Franka Emika Panda robot arm with a parallel gripper.\n"
     "Actions: 7 values: relative end-effector position x, y, z, relative euler angles x, y, z, "
     "gripper (+1 open, -1 close)\n"
     "Simulator: CALVIN (PyBullet)\n"
     "Camera: fixed 200x200 RGB camera looking at the desk; no gripper camera, no proprioception\n"
     "Instruction: open the drawer<|im_end|>\n"
     "<|im_start|>assistant\n"},
    {"maniskill", "pick up the cube",
     "User:\n"
     "Agent: an xMate3 robot arm with a Robotiq gripper.\n"
     "Actions: 8 values: 7 arm joint velocities and gripper\n"
     "Simulator: ManiSkill (SAPIEN)\n"
     "Camera: third-person RGB camera facing the robot\n"
     "Instruction: pick up the cube\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: an xMate3 robot arm with a Robotiq gripper.\n"
     "Actions: 8 values: 7 arm joint velocities and gripper\n"
     "Simulator: ManiSkill (SAPIEN)\n"
     "Camera: third-person RGB camera facing the robot\n"
     "Instruction: pick up the cube<|im_end|>\n"
     "<|im_start|>assistant\n"},
    {"habitat_pick", "pick up the apple",
     "User:\n"
     "Agent: a Fetch mobile manipulator with a 7-joint arm, a gripper and a wheeled base.\n"
     "Actions: 10 values: 7 arm joint controls, gripper, base linear and angular velocity\n"
     "Simulator: Habitat 2.0\n"
     "Camera: head-mounted RGB camera\n"
     "Instruction: pick up the apple\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: a Fetch mobile manipulator with a 7-joint arm, a gripper and a wheeled base.\n"
     "Actions: 10 values: 7 arm joint controls, gripper, base linear and angular velocity\n"
     "Simulator: Habitat 2.0\n"
     "Camera: head-mounted RGB camera\n"
     "Instruction: pick up the apple<|im_end|>\n"
     "<|im_start|>assistant\n"},
    {"habitat_place", "place the bowl on the table",
     "User:\n"
     "Agent: a Fetch mobile manipulator with a 7-joint arm, a gripper and a wheeled base.\n"
     "Actions: 10 values: 7 arm joint controls, gripper, base linear and angular velocity\n"
     "Simulator: Habitat 2.0\n"
     "Camera: head-mounted RGB camera\n"
     "Instruction: place the bowl on the table\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: a Fetch mobile manipulator with a 7-joint arm, a gripper and a wheeled base.\n"
     "Actions: 10 values: 7 arm joint controls, gripper, base linear and angular velocity\n"
     "Simulator: Habitat 2.0\n"
     "Camera: head-mounted RGB camera\n"
     "Instruction: place the bowl on the table<|im_end|>\n"
     "<|im_start|>assistant\n"},
    {"habitat_nav", "go to the sofa",
     "User:\n"
     "Agent: a Fetch mobile robot driving its wheeled base.\n"
     "Actions: 2 values: base linear and angular velocity\n"
     "Simulator: Habitat 2.0\n"
     "Camera: head-mounted RGB camera\n"
     "Instruction: go to the sofa\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: a Fetch mobile robot driving its wheeled base.\n"
     "Actions: 2 values: base linear and angular velocity\n"
     "Simulator: Habitat 2.0\n"
     "Camera: head-mounted RGB camera\n"
     "Instruction: go to the sofa<|im_end|>\n"
     "<|im_start|>assistant\n"},
    {"babyai", "pick up the red ball",
     "User:\n"
     "Agent: a red triangle agent in a 2D grid world.\n"
     "Actions: one of: left, right, forward, pickup, drop, toggle, done\n"
     "Simulator: BabyAI (MiniGrid)\n"
     "Camera: 336x336 top-down view of the whole grid\n"
     "Instruction: pick up the red ball\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: a red triangle agent in a 2D grid world.\n"
     "Actions: one of: left, right, forward, pickup, drop, toggle, done\n"
     "Simulator: BabyAI (MiniGrid)\n"
     "Camera: 336x336 top-down view of the whole grid\n"
     "Instruction: pick up the red ball<|im_end|>\n"
     "<|im_start|>assistant\n"},
    {"langr", "put a fruit in the fridge",
     "User:\n"
     "Agent: a Fetch mobile manipulator that runs high-level skills.\n"
     "Actions: one of 70 skills: nav <receptacle>, pick <object>, place <receptacle>, open or "
     "close the fridge or drawers 4 to 7\n"
     "Simulator: Habitat 2.0 (ReplicaCAD apartment)\n"
     "Camera: 336x336 head-mounted RGB camera\n"
     "Instruction: put a fruit in the fridge\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: a Fetch mobile manipulator that runs high-level skills.\n"
     "Actions: one of 70 skills: nav <receptacle>, pick <object>, place <receptacle>, open or "
     "close the fridge or drawers 4 to 7\n"
     "Simulator: Habitat 2.0 (ReplicaCAD apartment)\n"
     "Camera: 336x336 head-mounted RGB camera\n"
     "Instruction: put a fruit in the fridge<|im_end|>\n"
     "<|im_start|>assistant\n"},
    {"procgen", "collect the coin",
     "User:\n"
     "Agent: a player in a procedurally generated 2D arcade game.\n"
     "Actions: one of 15 moves: left_down, left, left_up, down, noop, up, right_down, right, "
     "right_up and the keys d, a, w, s, q, e\n"
     "Simulator: Procgen\n"
     "Camera: 64x64 view of the game screen\n"
     "Instruction: collect the coin\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: a player in a procedurally generated 2D arcade game.\n"
     "Actions: one of 15 moves: left_down, left, left_up, down, noop, up, right_down, right, "
     "right_up and the keys d, a, w, s, q, e\n"
     "Simulator: Procgen\n"
     "Camera: 64x64 view of the game screen\n"
     "Instruction: collect the coin<|im_end|>\n"
     "<|im_start|>assistant\n"},
    {"atari", "play Breakout",
     "User:\n"
     "Agent: a player of an Atari 2600 game.\n"
     "Actions: one of 18 joystick moves: noop, fire, up, right, left, down, upright, upleft, "
     "downright, downleft, upfire, rightfire, leftfire, downfire, uprightfire, upleftfire, "
     "downrightfire, downleftfire\n"
     "Simulator: Arcade Learning Environment\n"
     "Camera: full game screen, 160 wide by 210 high\n"
     "Instruction: play Breakout\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: a player of an Atari 2600 game.\n"
     "Actions: one of 18 joystick moves: noop, fire, up, right, left, down, upright, upleft, "
     "downright, downleft, upfire, rightfire, leftfire, downfire, uprightfire, upleftfire, "
     "downrightfire, downleftfire\n"
     "Simulator: Arcade Learning Environment\n"
     "Camera: full game screen, 160 wide by 210 high\n"
     "Instruction: play Breakout<|im_end|>\n"
     "<|im_start|>assistant\n"},
    {"android_control", "turn on airplane mode",
     "User:\n"
     "Agent: an assistant operating an Android phone.\n"
     "Actions: click <column> <row>, long_press <column> <row>, scroll <up|down|left|right>, "
     "open_app <app name>, input_text <text>, navigate_home, navigate_back or wait; a tap is a "
     "cell of a 50x50 grid over the screen\n"
     "Simulator: a real Android phone (Android Control recordings)\n"
     "Camera: screenshot of the 1080x1920 phone screen, resized to a square\n"
     "Instruction: turn on airplane mode\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: an assistant operating an Android phone.\n"
     "Actions: click <column> <row>, long_press <column> <row>, scroll <up|down|left|right>, "
     "open_app <app name>, input_text <text>, navigate_home, navigate_back or wait; a tap is a "
     "cell of a 50x50 grid over the screen\n"
     "Simulator: a real Android phone (Android Control recordings)\n"
     "Camera: screenshot of the 1080x1920 phone screen, resized to a square\n"
     "Instruction: turn on airplane mode<|im_end|>\n"
     "<|im_start|>assistant\n"},
    {"openx", "put the spoon in the pot",
     "User:\n"
     "Agent: a real robot arm with a gripper.\n"
     "Actions: 7 values: end-effector delta x, y, z, delta roll, pitch, yaw, gripper\n"
     "Simulator: real world (Open X-Embodiment)\n"
     "Camera: third-person RGB camera\n"
     "Instruction: put the spoon in the pot\n"
     "\n"
     "Agent:",
     "<|im_start|>user\n"
     "Agent: a real robot arm with a gripper.\n"
     "Actions: 7 values: end-effector delta x, y, z, delta roll, pitch, yaw, gripper\n"
     "Simulator: real world (Open X-Embodiment)\n"
     "Camera: third-person RGB camera\n"
     "Instruction: put the spoon in the pot<|im_end|>\n"
     "<|im_start|>assistant\n"},
};

gea::Domain tiny_domain() {
  gea::Domain d;
  d.name = "tiny";
  d.agent = "a test arm";
  d.actions = "";
  d.simulator = "none";
  d.camera = "";
  d.action_dim = 3;
  d.embodiment = "arm";
  return d;
}

}  // namespace

TEST_CASE("The prompts of GEA's 12 domains, raw and chatml", "[prompt]") {
  const gea::PromptFormatter raw(gea::ChatFormat::raw), chatml(gea::ChatFormat::chatml);
  REQUIRE(std::size(expected) == 12);
  for (const Expected& e : expected) {
    INFO(e.domain);
    const gea::Domain& d = gea::builtin_domains().at(e.domain);
    CHECK(raw.render(d, e.instruction) == e.raw);
    CHECK(chatml.render(d, e.instruction) == e.chatml);
  }
}

TEST_CASE("An OpenX subset has its own robot and action space", "[prompt]") {
  const gea::PromptFormatter raw;
  const gea::Domain& fractal = gea::builtin_domains().at("openx/fractal");
  CHECK(raw.render(fractal, "pick the coke can") ==
        "User:\n"
        "Agent: an Everyday Robots mobile manipulator with one arm and a gripper (RT-1 data).\n"
        "Actions: 13 values: end-effector delta x, y, z, delta roll, pitch, yaw, gripper, base "
        "delta x, y, base rotation, 3 episode-termination flags\n"
        "Simulator: real world (Open X-Embodiment)\n"
        "Camera: 320x256 head-mounted RGB camera\n"
        "Instruction: pick the coke can\n"
        "\n"
        "Agent:");
  CHECK(fractal.action_dim == 13);
  CHECK(gea::builtin_domains().at("openx/kuka").action_dim == 13);
  CHECK(gea::builtin_domains().at("openx/spoc").action_dim == 9);
}

TEST_CASE("An empty field leaves its line without a trailing space", "[prompt]") {
  const gea::PromptFormatter raw;
  CHECK(raw.render(tiny_domain(), "") ==
        "User:\n"
        "Agent: a test arm.\n"
        "Actions:\n"
        "Simulator: none\n"
        "Camera:\n"
        "Instruction:\n"
        "\n"
        "Agent:");
  // Only at the end of a line: an empty value inside a line keeps its spaces.
  const gea::PromptTemplate t("a {agent} b {camera}", {});
  CHECK(t.fill({{"agent", ""}, {"camera", ""}}) == "a  b");
}

TEST_CASE("A chatml system turn comes first", "[prompt]") {
  const gea::PromptFormatter f(gea::ChatFormat::chatml, "You are a helpful assistant.");
  CHECK(f.wrap("hi") ==
        "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n"
        "<|im_start|>user\nhi<|im_end|>\n<|im_start|>assistant\n");
  GEA_REQUIRE_THROWS(gea::PromptFormatter(gea::ChatFormat::raw, "system text"), gea::value_error,
                     Contains("chatml"));
  CHECK(gea::from_string<gea::ChatFormat>("chatml") == gea::ChatFormat::chatml);
  GEA_REQUIRE_THROWS(gea::from_string<gea::ChatFormat>("llama"), gea::value_error, Contains("'llama'"));
}

TEST_CASE("User fields, braces and the fields a template uses", "[prompt]") {
  const gea::PromptTemplate t("Robot {robot_id}: {agent} {{literal}} {instruction}, again {robot_id}",
                              {"robot_id"});
  CHECK(t.fields() == std::vector<std::string>{"robot_id", "agent", "instruction"});
  gea::Domain d = tiny_domain();
  d.fields["robot_id"] = "7";
  const gea::PromptFormatter f(t);
  CHECK(f.render(d, "wave") == "User:\nRobot 7: a test arm {literal} wave, again 7\n\nAgent:");
  // The caller's values override the domain's.
  CHECK(f.render(d, "wave", {{"robot_id", "8"}, {"agent", "B"}}) ==
        "User:\nRobot 8: B {literal} wave, again 8\n\nAgent:");
  CHECK(gea::PromptTemplate().body() == gea::PromptTemplate::gea_body);
}

TEST_CASE("A placeholder with no value is an error", "[prompt][errors]") {
  const gea::PromptFormatter f(gea::PromptTemplate("{agent} on {robot_id}", {"robot_id"}));
  GEA_REQUIRE_THROWS(f.render(tiny_domain(), "x"), gea::value_error,
                     Contains("gea::PromptTemplate::fill(): placeholder {robot_id} has no value"));
  GEA_REQUIRE_THROWS(gea::PromptTemplate().fill({{"agent", "a"}}), gea::value_error,
                     Contains("{actions} has no value"));
}

TEST_CASE("A malformed or unknown placeholder is an error", "[prompt][errors]") {
  using gea::PromptTemplate;
  GEA_REQUIRE_THROWS(PromptTemplate("Agent: {agnet}."), gea::format_error,
                     Contains("unknown placeholder {agnet} at offset 7"));
  GEA_REQUIRE_THROWS(PromptTemplate("x {robot_id}"), gea::format_error,
                     Contains("unknown placeholder {robot_id}"));
  GEA_REQUIRE_THROWS(PromptTemplate("x {agent"), gea::format_error, Contains("no closing '}'"));
  GEA_REQUIRE_THROWS(PromptTemplate("x {} y"), gea::format_error, Contains("not an identifier"));
  GEA_REQUIRE_THROWS(PromptTemplate("x {1a} y"), gea::format_error, Contains("{1a}"));
  GEA_REQUIRE_THROWS(PromptTemplate("x } y"), gea::format_error, Contains("unmatched '}' at offset 2"));
  GEA_REQUIRE_THROWS(PromptTemplate("x", {"bad name"}), gea::format_error, Contains("'bad name'"));
}

TEST_CASE("An unknown domain is an error that lists the known ones", "[prompt][errors]") {
  GEA_REQUIRE_THROWS(gea::builtin_domains().at("metaworld"), gea::value_error,
                     Contains("gea::DomainTable::at(): unknown domain 'metaworld' (known: "));
  GEA_REQUIRE_THROWS(gea::builtin_domains().at("metaworld"), gea::value_error,
                     Contains("meta_world"));
  CHECK(gea::builtin_domains().find("metaworld") == nullptr);
  GEA_REQUIRE_THROWS(gea::DomainTable().at("x"), gea::value_error, Contains("(known: none)"));
}

TEST_CASE("The domain table holds GEA's domains with their action spaces", "[prompt]") {
  const gea::DomainTable& t = gea::builtin_domains();
  for (const char* name : {"meta_world", "calvin", "maniskill", "habitat_pick", "habitat_place",
                           "habitat_nav", "babyai", "langr", "procgen", "atari", "android_control",
                           "openx"})
    CHECK(t.contains(name));
  // Native dims of docs/paper.md.
  CHECK(t.at("meta_world").action_dim == 4);
  CHECK(t.at("calvin").action_dim == 7);
  CHECK(t.at("maniskill").action_dim == 8);
  CHECK(t.at("habitat_pick").action_dim == 10);
  CHECK(t.at("habitat_place").action_dim == 10);
  CHECK(t.at("habitat_nav").action_dim == 2);
  CHECK(t.at("langr").action_words.size() == 70);
  CHECK(t.at("babyai").action_words.size() == 7);
  CHECK(t.at("procgen").action_words.size() == 15);
  CHECK(t.at("atari").action_words.size() == 18);
  CHECK(t.at("android_control").action_kind == gea::ActionKind::mixed);
  CHECK(t.at("android_control").action_words.size() == 8);
  CHECK((t.at("calvin").observation == gea::ImageSize{200, 200}));
  CHECK((t.at("android_control").observation == gea::ImageSize{1080, 1920}));
  for (const std::string& name : t.names()) {
    const gea::Domain& d = t.at(name);
    CHECK(d.action_dim <= gea::gea_padded_dim);
  }
}

TEST_CASE("Domain::validate rejects unusable domains", "[prompt][errors]") {
  gea::Domain d = tiny_domain();
  d.validate();
  d.action_dim = 0;
  GEA_REQUIRE_THROWS(d.validate(), gea::value_error, Contains("action_dim > 0"));
  d = tiny_domain();
  d.embodiment.clear();
  GEA_REQUIRE_THROWS(d.validate(), gea::value_error, Contains("embodiment"));
  d = tiny_domain();
  d.action_words = {"x"};
  GEA_REQUIRE_THROWS(d.validate(), gea::value_error, Contains("no action words"));
  d = tiny_domain();
  d.action_kind = gea::ActionKind::discrete;
  d.action_dim = 0;
  GEA_REQUIRE_THROWS(d.validate(), gea::value_error, Contains("needs action words"));
  d.action_words = {"a", "b", "a"};
  GEA_REQUIRE_THROWS(d.validate(), gea::value_error, Contains("'a' appears twice"));
  d.action_words = {"a", ""};
  GEA_REQUIRE_THROWS(d.validate(), gea::value_error, Contains("action word 1 is empty"));
  d.action_kind = gea::ActionKind::mixed;
  d.action_words = {"click", "long press"};
  GEA_REQUIRE_THROWS(d.validate(), gea::value_error, Contains("single word"));
  d.name.clear();
  GEA_REQUIRE_THROWS(d.validate(), gea::value_error, Contains("no name"));
  gea::DomainTable t;
  t.add(tiny_domain());
  GEA_REQUIRE_THROWS(t.add(tiny_domain()), gea::value_error, Contains("'tiny' is already present"));
  CHECK(gea::from_string<gea::ActionKind>("mixed") == gea::ActionKind::mixed);
  GEA_REQUIRE_THROWS(gea::from_string<gea::ActionKind>("hybrid"), gea::value_error, Contains("'hybrid'"));
}
