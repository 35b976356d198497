#!/usr/bin/env python3
"""Writes include/gea/prompt/builtin_domains.hpp from data/domains.json.

The header holds the same domain table as the JSON file, compiled in, so a
program needs neither the file nor nlohmann/json at run time. Run it after
editing data/domains.json (standard library only):

    python3 tools/gen_builtin_domains.py

tests/prompt checks that the header and the file hold the same table.
"""
import json
import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent
SOURCE = ROOT / "data" / "domains.json"
TARGET = ROOT / "include" / "gea" / "prompt" / "builtin_domains.hpp"

HEAD = """\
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
"""

TAIL = """\
  });
  return table;
}

}  // namespace gea
"""


def lit(s):
    return json.dumps(s, ensure_ascii=False)


def long_lit(s, indent, width=100):
    """A string literal, split at spaces into adjacent literals to fit `width`."""
    room = width - len(indent) - 3  # quotes and the comma after the last piece
    if len(lit(s)) <= room + 2:
        return lit(s)
    pieces, cur = [], ""
    for word in s.split(" "):
        if cur and len(lit(cur + word)) > room:
            pieces.append(cur)
            cur = ""
        cur += word + " "
    pieces.append(cur[:-1])
    return ("\n" + indent).join(lit(p) for p in pieces)


def wrapped(items, indent, width=100):
    """C++ braced list of string literals, wrapped to `width` columns."""
    if not items:
        return "{}"
    lines, cur = [], "{"
    for i, item in enumerate(items):
        piece = lit(item) + ("," if i + 1 < len(items) else "}")
        if len(cur) > 1 and len(indent) + len(cur) + 1 + len(piece) > width:
            lines.append(cur)
            cur = " " + piece
        else:
            cur += ("" if cur == "{" else " ") + piece
    lines.append(cur)
    return ("\n" + indent).join(lines)


def main():
    doc = json.loads(SOURCE.read_text(encoding="utf-8"))
    out = [HEAD]
    ind = " " * 10
    for name, d in doc["domains"].items():
        a = d["action"]
        kind = a["kind"]
        obs = d.get("observation", {"width": 0, "height": 0})
        fields = d.get("fields", {})
        field_list = "{" + ", ".join("{%s, %s}" % (lit(k), lit(v)) for k, v in fields.items()) + "}"
        args = [
            lit(name), long_lit(d["agent"], ind), long_lit(d["actions"], ind),
            long_lit(d["simulator"], ind), long_lit(d["camera"], ind),
            "ActionKind::" + kind, str(a.get("dim", 0)), lit(a.get("embodiment", "")),
            wrapped(a.get("words", []), ind),
            "ImageSize{%d, %d}" % (obs["width"], obs["height"]),
            field_list,
        ]
        out.append("      detail::builtin_domain(\n" + ind + (",\n" + ind).join(args) + "),\n")
    out.append(TAIL)
    TARGET.write_text("".join(out), encoding="utf-8")
    print(f"wrote {TARGET.relative_to(ROOT)} ({len(doc['domains'])} domains)")


if __name__ == "__main__":
    main()
