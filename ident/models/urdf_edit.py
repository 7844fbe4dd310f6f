"""Edits of a URDF's text that leave every other byte as it was.

:func:`locate` finds, with expat's byte offsets, the ``<link>`` and ``<joint>`` elements of a
URDF and the children an export rewrites (``<inertial>``, ``<dynamics>``), with their parent and
child links; :func:`splice` applies replacements of byte ranges. Everything else (visuals,
collisions, limits, transmissions, comments, the XML declaration, formatting) is copied
unchanged, which an XML parse-and-write round trip would not do (comments, namespaces and
attribute quoting would change).
"""

from __future__ import annotations

import re
import xml.parsers.expat
from collections.abc import Iterable
from dataclasses import dataclass, field

from ident.errors import ModelError


@dataclass
class Element:
    """Where one element sits in the file: bytes ``[start, end)``; the start tag ends at
    ``tag_end``, the end tag starts at ``close``; ``empty`` for ``<tag .../>``."""

    tag: str
    attributes: dict[str, str]
    start: int
    tag_end: int
    end: int = -1
    close: int = -1
    empty: bool = False
    children: dict[str, list[Element]] = field(default_factory=dict)

    def child(self, tag: str) -> Element | None:
        """The first direct child ``tag`` (``None`` if absent)."""
        found = self.children.get(tag)
        return found[0] if found else None


@dataclass(frozen=True)
class Document:
    """A URDF's bytes and its elements: the ``<robot>`` root, its links and joints by name, and
    the line break it uses (new lines are written with it)."""

    data: bytes
    robot: Element
    links: dict[str, Element]
    joints: dict[str, Element]
    newline: bytes = b"\n"

    def joint_links(self, name: str) -> tuple[str, str]:
        """``(parent link, child link)`` of a joint."""
        joint = self.joints[name]
        parent, child = (joint.child(role) for role in ("parent", "child"))
        return ("" if parent is None else parent.attributes.get("link", ""),
                "" if child is None else child.attributes.get("link", ""))

    def indent(self, at: int) -> bytes | None:
        """The blanks before offset ``at`` on its line, ``None`` if something else precedes it there."""
        line = self.data.rfind(b"\n", 0, at) + 1
        blanks = self.data[line:at]
        return blanks if not blanks.strip() else None

    def replace(self, element: Element, lines: list[str]) -> tuple[int, int, bytes]:
        """The edit replacing ``element`` with ``lines`` (indented as it was)."""
        return element.start, element.end, self._block(lines, self.indent(element.start))

    def append(self, parent: Element, lines: list[str], step: str = "  ") -> tuple[int, int, bytes]:
        """The edit adding ``lines`` as the last child of ``parent`` (an empty ``<tag/>`` is
        opened and closed), one indentation ``step`` deeper than the parent."""
        if parent.empty:
            indent = self.indent(parent.start)
            opening = self.data[parent.start:parent.tag_end - 1].rstrip()[:-1].rstrip() + b">"
            body = self._block(lines, None if indent is None else indent + step.encode())
            if indent is None:
                return parent.start, parent.end, opening + body + f"</{parent.tag}>".encode()
            return parent.start, parent.end, (opening + self.newline + indent + step.encode() + body + self.newline
                                              + indent + f"</{parent.tag}>".encode())
        indent = self.indent(parent.close)
        if indent is None:
            return parent.close, parent.close, self._block(lines, None)
        return parent.close, parent.close, step.encode() + self._block(lines, indent + step.encode()) + self.newline + indent

    def _block(self, lines: list[str], indent: bytes | None) -> bytes:
        """``lines`` on lines of their own after ``indent`` (the first continues the current
        line), or on one line if ``indent`` is ``None``."""
        if indent is None:
            return "".join(line.strip() for line in lines).encode()
        return (self.newline + indent).join(line.encode() for line in lines)


def _tag_end(data: bytes, start: int) -> int:
    """Offset just after the ``>`` closing the start tag at ``start`` (quotes respected)."""
    quote = None
    for k in range(start, len(data)):
        c = data[k:k + 1]
        if quote is not None:
            if c == quote:
                quote = None
        elif c in (b'"', b"'"):
            quote = c
        elif c == b">":
            return k + 1
    return len(data)


def locate(data: bytes, file: str) -> Document:
    """The elements of a URDF file's bytes.

    Raises
    ------
    ModelError
        Not well-formed XML, not UTF-8, no ``<robot>`` root, or links or joints without a name
        or with the same name.
    """
    declared = re.match(rb"<\?xml[^>]*encoding\s*=\s*['\"]([^'\"]+)['\"]", data.lstrip(b"\xef\xbb\xbf \t\r\n"))
    if declared and declared.group(1).decode("ascii", "replace").lower().replace("_", "-") not in ("utf-8", "utf8", "us-ascii", "ascii"):
        raise ModelError(f"{file}: declares encoding {declared.group(1).decode('ascii', 'replace')!r}; "
                         "export reads UTF-8 URDFs: convert the file to UTF-8")
    parser = xml.parsers.expat.ParserCreate()
    stack: list[Element] = []
    top: list[Element] = []

    def start(tag: str, attributes: dict[str, str]) -> None:
        at = parser.CurrentByteIndex
        end = _tag_end(data, at)
        element = Element(tag, attributes, at, end, empty=data[at:end - 1].rstrip().endswith(b"/"))
        if stack:
            stack[-1].children.setdefault(tag, []).append(element)
        else:
            top.append(element)
        stack.append(element)

    def finish(tag: str) -> None:
        element = stack.pop()
        element.close = element.tag_end if element.empty else parser.CurrentByteIndex
        element.end = element.tag_end if element.empty else data.index(b">", element.close) + 1

    parser.StartElementHandler = start
    parser.EndElementHandler = finish
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise ModelError(f"{file}: not valid URDF XML ({exc}); fix the file") from None
    robot = top[0]
    if robot.tag != "robot":
        raise ModelError(f"{file}: top element is <{robot.tag}>; a URDF starts with <robot>")
    newline = b"\r\n" if b"\r\n" in data else b"\n"
    return Document(data, robot, _named(robot, "link", file), _named(robot, "joint", file), newline)


def _named(robot: Element, tag: str, file: str) -> dict[str, Element]:
    out: dict[str, Element] = {}
    for element in robot.children.get(tag, []):
        name = element.attributes.get("name")
        if not name:
            raise ModelError(f"{file}: a <{tag}> has no name attribute")
        if name in out:
            raise ModelError(f"{file}: two <{tag}> elements are named {name!r}")
        out[name] = element
    return out


def splice(data: bytes, edits: Iterable[tuple[int, int, bytes]]) -> bytes:
    """``data`` with each byte range ``[start, end)`` replaced (ranges must not overlap; an empty
    range inserts)."""
    out, last = [], 0
    for start, end, text in sorted(edits, key=lambda e: (e[0], e[1])):
        if start < last:
            raise ValueError(f"overlapping edits at byte {start}")
        out += [data[last:start], text]
        last = end
    out.append(data[last:])
    return b"".join(out)


def comment(text: str) -> str:
    """An XML comment of ``text`` (``--`` cannot occur inside one)."""
    return "<!-- " + text.replace("--", "- -") + " -->"


def urdf_number(value: float) -> str:
    """A number as a URDF attribute writes it: 12 significant digits, round-off below 1e-12 as 0."""
    return "0" if abs(value) < 1e-12 else f"{float(value):.12g}"


def urdf_vector(values: Iterable[float]) -> str:
    """Numbers separated by spaces (``xyz``, ``rpy``, ``axis``), each by :func:`urdf_number`."""
    return " ".join(urdf_number(v) for v in values)
