#!/usr/bin/env python3
"""List the Rust functions in crates/ and services/ longer than a threshold (issue #15).

Usage: python3 scripts/fn_lengths.py [--max N] [--check] [ROOT ...]

Every `.rs` file below crates/ and services/ (or the ROOT folders given) is read, except those in a
`tests/`, `benches/` or `fuzz/` folder. Each `fn` item with a body (free functions, methods, trait default
methods, nested fns) is measured from the line of its `fn` keyword to the line of its closing brace,
inclusive. A nested fn (or a closure) is counted within its parent and is also listed on its own when it is
itself over the threshold. Items under `#[cfg(test)]` (usually the `mod tests` block) and `#[test]`
functions are skipped, as are their bodies.

Output: one line `lines path:line name` per function over the threshold (default 120), longest first (then
by path and line). With --check the exit status is 1 when any function is listed, else 0.

The scanner is a small lexer, not a parser: it skips line and block comments (nested), string literals,
byte strings, raw strings (r"..", r#".."#, br#".."#), char and byte literals ('{', b'}', '\\'', '\\u{7b}'),
and tells lifetimes ('a, 'static) from char literals, so braces inside any of these are not counted.
"""

import argparse
import os
import re
import sys

SKIP_DIRS = {"tests", "benches", "fuzz", "target"}
IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def tokens(src):
    """Yield (kind, text, line) for the tokens that matter: identifiers, '{', '}', ';', '#', '[', ']', '(', ')'.

    Comments and literals are consumed without yielding (a literal yields ('lit', '', line) so that an
    attribute such as #[cfg(test)] can still be read token by token).
    """
    i, n, line = 0, len(src), 1
    while i < n:
        c = src[i]
        if c == "\n":
            line += 1
            i += 1
        elif c.isspace():
            i += 1
        elif src.startswith("//", i):
            j = src.find("\n", i)
            i = n if j < 0 else j
        elif src.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if src.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif src.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    if src[i] == "\n":
                        line += 1
                    i += 1
        elif c in "rb" and re.match(r"(br|rb|r)#*\"", src[i:i + 260]):
            m = re.match(r"(br|rb|r)(#*)\"", src[i:])
            end = '"' + m.group(2)
            j = src.find(end, i + m.end())
            j = n if j < 0 else j + len(end)
            line += src.count("\n", i, j)
            yield ("lit", "", line)
            i = j
        elif c == '"' or (c == "b" and src.startswith('b"', i)):
            i += 1 if c == '"' else 2
            start = i
            while i < n and src[i] != '"':
                i += 2 if src[i] == "\\" else 1
            line += src.count("\n", start, i)
            i += 1
            yield ("lit", "", line)
        elif c == "'" or (c == "b" and src.startswith("b'", i)):
            k = i + (1 if c == "'" else 2)
            # A char literal: 'x' or an escape '\..' up to its closing quote; otherwise a lifetime or label.
            if k < n and src[k] == "\\":
                j = k + 2
                while j < n and src[j] != "'":
                    j += 1
                i = j + 1
                yield ("lit", "", line)
            elif k + 1 < n and src[k + 1] == "'" and src[k] != "\n":
                i = k + 2
                yield ("lit", "", line)
            else:
                i = k  # lifetime: the identifier that follows is read as an identifier
        elif c.isalpha() or c == "_":
            m = IDENT.match(src, i)
            yield ("id", m.group(0), line)
            i = m.end()
        elif c.isdigit():
            m = re.match(r"[0-9][0-9A-Za-z_]*(\.[0-9][0-9A-Za-z_]*)?", src[i:i + 80])
            i += m.end()
        elif c in "{};#[]()!<>":
            yield (c, c, line)
            i += 1
        else:
            i += 1


def functions(src):
    """Return [(start_line, end_line, name)] for every fn with a body outside test code."""
    toks = list(tokens(src))
    out = []
    # The open braces: (name, start line) for a fn body, None for any other block, and whether the block is
    # test code (a #[test] fn, a #[cfg(test)] item, or anything inside one).
    stack = []
    pending_test = False  # an attribute #[test] / #[cfg(test)] seen, applying to the next item
    pending_fn = None  # (name, line, test) of a fn whose body brace has not come yet
    depth = 0  # () and [] depth inside a fn signature: `[u8; 4]` does not end it, `(` ... `{` ... is no body
    i = 0
    while i < len(toks):
        kind, text, line = toks[i]
        if kind == "#":
            j = i + 1
            if j < len(toks) and toks[j][0] == "!":
                j += 1
            if j < len(toks) and toks[j][0] == "[":
                level, k, words = 0, j, []
                while k < len(toks):
                    if toks[k][0] == "[":
                        level += 1
                    elif toks[k][0] == "]":
                        level -= 1
                        if level == 0:
                            break
                    words.append(toks[k][1])
                    k += 1
                attr = "".join(words[1:])
                if attr in ("test", "cfg(test)", "bench") or attr.endswith("::test"):
                    pending_test = True
                i = k + 1
                continue
        in_test = bool(stack) and stack[-1][1]
        if kind == "id" and text == "fn" and pending_fn is None:
            nxt = toks[i + 1] if i + 1 < len(toks) else None
            if nxt and nxt[0] == "id":
                pending_fn = (nxt[1], line, pending_test or in_test)
                pending_test = False
                depth = 0
                i += 2
                continue
        if kind in "([" and pending_fn is not None:
            depth += 1
        elif kind in ")]" and pending_fn is not None:
            depth -= 1
        elif kind == ";":
            if pending_fn is not None and depth == 0:
                pending_fn = None  # a declaration without a body (trait method, extern fn)
            pending_test = False
        elif kind == "{":
            if pending_fn is not None and depth == 0:
                name, start, test = pending_fn
                pending_fn = None
                stack.append(((name, start), test))
            else:
                stack.append((None, pending_test or in_test))
            pending_test = False
        elif kind == "}" and stack:
            fn, test = stack.pop()
            if fn is not None and not test:
                out.append((fn[1], line, fn[0]))
        i += 1
    return out


def rs_files(roots):
    for root in roots:
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS)
            for f in sorted(filenames):
                if f.endswith(".rs"):
                    yield os.path.join(dirpath, f)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max", type=int, default=120, help="longest allowed function, in lines (default 120)")
    ap.add_argument("--check", action="store_true", help="exit 1 when any function is longer than --max")
    ap.add_argument("roots", nargs="*", help="folders to scan (default: crates services, from the repo root)")
    args = ap.parse_args(argv)
    if args.roots:
        roots = args.roots
    else:
        top = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        roots = [os.path.relpath(os.path.join(top, d)) for d in ("crates", "services")]
    rows = []
    for path in rs_files(roots):
        with open(path, encoding="utf-8") as fh:
            src = fh.read()
        for start, end, name in functions(src):
            lines = end - start + 1
            if lines > args.max:
                rows.append((lines, path, start, name))
    rows.sort(key=lambda r: (-r[0], r[1], r[2]))
    for lines, path, start, name in rows:
        print(f"{lines} {path}:{start} {name}")
    return 1 if args.check and rows else 0


if __name__ == "__main__":
    sys.exit(main())
