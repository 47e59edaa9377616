"""The KUKA RSI Ethernet protocol, shared by the PC side (the bridge) and the simulated controller.

Three things live here and nowhere else:

* :func:`parse_rsi_config` / :func:`load_rsi_config`: the controller's own
  ``RSI_EthernetConfig.xml`` (``CONFIG`` with ``IP_NUMBER``, ``PORT``,
  ``SENTYPE``, ``ONLYSEND``; ``SEND/ELEMENTS`` and ``RECEIVE/ELEMENTS`` with
  ``TAG``, ``TYPE``, ``INDX``, ``HOLDON``).
* :class:`DatagramFormat`: a precompiled ``%``-template per datagram layout, so
  that a reply is one string formatting call (``"/>`` with no space, DOUBLE
  values with 6 decimals, the IPOC last), and :func:`parse_datagram`, a strict
  regex parser for ``<Rob Type="KUKA">`` and ``<Sen Type="...">`` documents.
* The correction model (:func:`correction_between`, :func:`apply_correction`):
  how an ``RKorr`` (X, Y, Z in mm, A, B, C in deg, in the base frame) moves
  the TCP. A correction ``(dX, dY, dZ, A, B, C)`` maps a pose ``(R, p)`` to
  ``(Rabc(A, B, C) @ R, p + d)``: translation added in base, orientation
  rotated about base axes through the TCP (the TCP does not swing). In
  ``#ABSOLUTE`` mode the correction is taken from the pose where RSI started
  (``RSol``); in ``#RELATIVE`` mode it is an increment from the current pose.

Units on the wire: mm and degrees. Tags follow the controller: ``DEF_RIst``
expands to ``<RIst X Y Z A B C/>``, ``RKorr.X`` is attribute X of
``<RKorr/>``, a tag without a dot (``DiO``, ``Stop``) is a text element.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from weld_core.frames import kuka_abc_to_matrix, matrix_to_kuka_abc
from weld_rsi_bridge.errors import MalformedDatagram, RsiConfigError

CARTESIAN_AXES = ('X', 'Y', 'Z', 'A', 'B', 'C')
JOINT_AXES = ('A1', 'A2', 'A3', 'A4', 'A5', 'A6')
EXTERNAL_AXES = ('E1', 'E2', 'E3', 'E4', 'E5', 'E6')

# The controller's internal (DEF_) values and the element each becomes on the wire.
_DEF_TAGS: dict[str, tuple[str, tuple[str, ...]]] = {
    'DEF_RIst': ('RIst', CARTESIAN_AXES),
    'DEF_RSol': ('RSol', CARTESIAN_AXES),
    'DEF_AIPos': ('AIPos', JOINT_AXES),
    'DEF_ASPos': ('ASPos', JOINT_AXES),
    'DEF_EIPos': ('EIPos', EXTERNAL_AXES),
    'DEF_ESPos': ('ESPos', EXTERNAL_AXES),
    'DEF_MACur': ('MACur', JOINT_AXES),
    'DEF_MECur': ('MECur', EXTERNAL_AXES),
    'DEF_Delay': ('Delay', ('D',)),
    'DEF_EStr': ('EStr', ()),
}
_TYPES = ('DOUBLE', 'LONG', 'BOOL', 'STRING')
_FORMAT_OF_TYPE = {'DOUBLE': '%.6f', 'LONG': '%d', 'BOOL': '%d', 'STRING': '%s'}
# What the fast matcher accepts per TYPE: finite decimals only (no nan/inf/exponent).
_PATTERN_OF_TYPE = {'DOUBLE': r'(-?\d+(?:\.\d*)?)', 'LONG': r'(-?\d+)', 'BOOL': r'(-?\d+)',
                    'STRING': r'([^"<>]*)'}


@dataclass(frozen=True)
class RsiElement:
    """One ``ELEMENT`` of the SEND or RECEIVE section.

    Attributes:
        tag: The TAG as written (``DEF_RIst``, ``RKorr.X``, ``DiO``).
        type: ``DOUBLE``, ``LONG``, ``BOOL`` or ``STRING``.
        indx: ``INTERNAL`` or the RSI object channel number as a string.
        holdon: ``HOLDON="1"``: on a late cycle the controller reuses the last value.
    """

    tag: str
    type: str
    indx: str
    holdon: bool = False


@dataclass(frozen=True)
class RsiConfig:
    """An RSI_EthernetConfig.xml.

    Attributes:
        ip_number: IP_NUMBER, the address of the PC the controller sends to.
        port: PORT, the PC's UDP port.
        sentype: SENTYPE, the ``Type`` the PC writes in ``<Sen Type="...">``.
        onlysend: ONLYSEND, True when the controller expects no answers.
        send: SEND elements (controller to PC), in file order.
        receive: RECEIVE elements (PC to controller), in file order.
    """

    ip_number: str
    port: int
    sentype: str
    onlysend: bool
    send: tuple[RsiElement, ...]
    receive: tuple[RsiElement, ...]

    def send_fields(self) -> tuple[tuple[str, str | None, str], ...]:
        """Fields of the ``<Rob>`` datagram: (element, attribute or None, TYPE), IPOC excluded."""
        return _expand(self.send, 'SEND')

    def receive_fields(self) -> tuple[tuple[str, str | None, str], ...]:
        """Fields of the ``<Sen>`` datagram: (element, attribute or None, TYPE), IPOC excluded."""
        return _expand(self.receive, 'RECEIVE')

    def receive_holdon(self) -> dict[str, bool]:
        """HOLDON of each received field, keyed ``Element.attr`` or ``Element``."""
        out: dict[str, bool] = {}
        for element in self.receive:
            for name, attr, _ in _expand((element,), 'RECEIVE'):
                out[field_key(name, attr)] = element.holdon
        return out


def field_key(element: str, attribute: str | None) -> str:
    """The flat key of a datagram field: ``RIst.X`` for an attribute, ``DiO`` for a text element."""
    return element if attribute is None else f'{element}.{attribute}'


def _expand(elements: tuple[RsiElement, ...], section: str) -> tuple[tuple[str, str | None, str], ...]:
    fields: list[tuple[str, str | None, str]] = []
    for element in elements:
        if element.tag in _DEF_TAGS:
            name, attributes = _DEF_TAGS[element.tag]
            if attributes:
                fields.extend((name, a, element.type) for a in attributes)
            else:
                fields.append((name, None, element.type))
        elif element.tag.startswith('DEF_'):
            raise RsiConfigError(f'{section} ELEMENT TAG={element.tag!r}: unsupported internal value '
                                 f'(supported: {sorted(_DEF_TAGS)})')
        elif '.' in element.tag:
            name, attribute = element.tag.split('.', 1)
            fields.append((name, attribute, element.type))
        else:
            fields.append((element.tag, None, element.type))
    seen: set[str] = set()
    for name, attribute, _ in fields:
        key = field_key(name, attribute)
        if key in seen:
            raise RsiConfigError(f'{section} ELEMENTS: {key!r} appears twice')
        seen.add(key)
    return tuple(fields)


def _text(root: ET.Element, path: str) -> str:
    node = root.find(path)
    if node is None or node.text is None or not node.text.strip():
        raise RsiConfigError(f'RSI config: missing {path}')
    return node.text.strip()


def _elements(root: ET.Element, section: str) -> tuple[RsiElement, ...]:
    parent = root.find(f'{section}/ELEMENTS')
    if parent is None:
        raise RsiConfigError(f'RSI config: missing {section}/ELEMENTS')
    elements = []
    for i, node in enumerate(parent.findall('ELEMENT')):
        where = f'{section} ELEMENT #{i + 1}'
        tag = node.get('TAG', '').strip()
        if not tag or not re.fullmatch(r'[A-Za-z_]\w*(\.\w+)?', tag):
            raise RsiConfigError(f'{where}: TAG {tag!r} is missing or not a valid name')
        type_ = node.get('TYPE', '').strip().upper()
        if type_ not in _TYPES:
            raise RsiConfigError(f'{where} ({tag}): TYPE {node.get("TYPE")!r} is not one of {_TYPES}')
        indx = node.get('INDX', '').strip()
        if indx != 'INTERNAL' and not indx.isdigit():
            raise RsiConfigError(f'{where} ({tag}): INDX {indx!r} must be INTERNAL or a channel number')
        holdon = node.get('HOLDON', '0').strip()
        if holdon not in ('0', '1'):
            raise RsiConfigError(f'{where} ({tag}): HOLDON {holdon!r} must be 0 or 1')
        elements.append(RsiElement(tag, type_, indx, holdon == '1'))
    return tuple(elements)


def parse_rsi_config(text: str) -> RsiConfig:
    """Parse the text of an RSI_EthernetConfig.xml.

    Args:
        text: The XML document (``<ROOT><CONFIG>...<SEND>...<RECEIVE>...``).

    Returns:
        The configuration.

    Raises:
        RsiConfigError: Unreadable XML or an invalid field; the message names it.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RsiConfigError(f'RSI config is not well-formed XML: {exc}') from exc
    if root.tag != 'ROOT':
        raise RsiConfigError(f'RSI config: root element is <{root.tag}>, expected <ROOT>')
    port_text = _text(root, 'CONFIG/PORT')
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise RsiConfigError(f'RSI config: CONFIG/PORT {port_text!r} is not a port number 1..65535')
    onlysend = _text(root, 'CONFIG/ONLYSEND').upper() if root.find('CONFIG/ONLYSEND') is not None \
        else 'FALSE'
    if onlysend not in ('TRUE', 'FALSE'):
        raise RsiConfigError(f'RSI config: CONFIG/ONLYSEND {onlysend!r} must be TRUE or FALSE')
    sentype = _text(root, 'CONFIG/SENTYPE')
    if '"' in sentype or '<' in sentype:
        raise RsiConfigError(f'RSI config: CONFIG/SENTYPE {sentype!r} contains quotes or markup')
    config = RsiConfig(ip_number=_text(root, 'CONFIG/IP_NUMBER'), port=int(port_text),
                       sentype=sentype, onlysend=onlysend == 'TRUE',
                       send=_elements(root, 'SEND'), receive=_elements(root, 'RECEIVE'))
    config.send_fields()      # validates the expansion (unknown DEF_, duplicates)
    config.receive_fields()
    return config


def load_rsi_config(path: str | Path) -> RsiConfig:
    """Read and parse an RSI_EthernetConfig.xml file.

    Raises:
        RsiConfigError: The file cannot be read or is invalid.
    """
    try:
        text = Path(path).read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as exc:
        raise RsiConfigError(f'cannot read RSI config {str(path)!r}: {exc}') from exc
    try:
        return parse_rsi_config(text)
    except RsiConfigError as exc:
        raise RsiConfigError(f'{path}: {exc}') from exc


# --- datagrams -------------------------------------------------------------------


class DatagramFormat:
    """A precompiled datagram layout: ``<Root Type="T"><Elem a="%.6f" .../>...<IPOC>%d</IPOC></Root>``.

    Formatting is a single ``%`` operation on a tuple of values in
    :attr:`keys` order, followed by the IPOC: little allocation per cycle.
    :meth:`format_head` formats everything but the IPOC, so that a reply can be
    prepared ahead and the IPOC spliced in when the datagram it answers
    arrives (``head + ipoc_bytes + tail``). :meth:`matcher` compiles the same
    layout into a strict bytes regex (one group per field, then the IPOC), the
    fast reader for datagrams of exactly this layout.
    """

    def __init__(self, root: str, type_: str, fields: tuple[tuple[str, str | None, str], ...],
                 fixed: dict | None = None):
        """Build the template.

        Args:
            root: ``Rob`` or ``Sen``.
            type_: The Type attribute (``KUKA`` for the robot, SENTYPE for the PC).
            fields: (element, attribute or None, TYPE) in wire order, IPOC excluded.
            fixed: Values of fields that never change, keyed like :attr:`keys`: they are
                written into the template once and drop out of :attr:`keys`.
        """
        fixed = fixed or {}
        parts = [f'<{root} Type="{type_}">']
        patterns = [re.escape(parts[0])]
        keys: list[str] = []

        def slot(key: str, type_i: str) -> tuple[str, str]:
            if key in fixed:
                text = _FORMAT_OF_TYPE[type_i] % fixed[key]
                return text.replace('%', '%%'), re.escape(text)
            keys.append(key)
            return _FORMAT_OF_TYPE[type_i], _PATTERN_OF_TYPE[type_i]

        i = 0
        while i < len(fields):
            name, attribute, type_i = fields[i]
            if attribute is None:
                text, pattern = slot(name, type_i)
                parts.append(f'<{name}>{text}</{name}>')
                patterns.append(f'<{name}>{pattern}</{name}>')
                i += 1
                continue
            attrs, attr_patterns = [], []
            # Attributes of one element are contiguous in the config; group them.
            while i < len(fields) and fields[i][0] == name and fields[i][1] is not None:
                text, pattern = slot(field_key(name, fields[i][1]), fields[i][2])
                attrs.append(f'{fields[i][1]}="{text}"')
                attr_patterns.append(f'{fields[i][1]}="{pattern}"')
                i += 1
            parts.append(f'<{name} {" ".join(attrs)}/>')
            patterns.append(f'<{name} {" ".join(attr_patterns)}/>')
        self.root = root
        self.type = type_
        self.fields = fields
        self.keys: tuple[str, ...] = tuple(keys)
        self.head_template = ''.join(parts) + '<IPOC>'
        self.tail = f'</IPOC></{root}>'.encode('ascii')
        self.template = self.head_template + '%d' + self.tail.decode('ascii')
        self._pattern = ''.join(patterns) + r'<IPOC>(\d+)</IPOC>' + re.escape(f'</{root}>')
        self._fixed = dict(fixed)

    def format(self, values: tuple, ipoc: int) -> bytes:
        """The datagram bytes.

        Args:
            values: One value per :attr:`keys` entry (mm/deg for DOUBLE, int for LONG/BOOL).
            ipoc: The IPOC.
        """
        return (self.template % (*values, ipoc)).encode('ascii')

    def format_head(self, values: tuple) -> bytes:
        """Everything before the IPOC digits (ends with ``<IPOC>``); append the IPOC and :attr:`tail`."""
        return (self.head_template % values).encode('ascii')

    def with_fixed(self, fixed: dict) -> DatagramFormat:
        """The same layout with more fields fixed (see ``fixed`` of the constructor)."""
        return DatagramFormat(self.root, self.type, self.fields, {**self._fixed, **fixed})

    def matcher(self) -> re.Pattern:
        """A compiled bytes regex of exactly this layout: ``fullmatch`` it against a datagram.

        Group ``k + 1`` holds the text of ``keys[k]``, the last group the IPOC
        digits. Numbers must be plain decimals (finite); anything else, or any
        other spacing or element order, does not match (parse those with
        :func:`parse_datagram`).
        """
        return re.compile(self._pattern.encode('ascii'))


def rob_format(config: RsiConfig) -> DatagramFormat:
    """The ``<Rob Type="KUKA">`` layout a controller with this config sends."""
    return DatagramFormat('Rob', 'KUKA', config.send_fields())


def sen_format(config: RsiConfig) -> DatagramFormat:
    """The ``<Sen Type="SENTYPE">`` layout the PC answers with."""
    return DatagramFormat('Sen', config.sentype, config.receive_fields())


@dataclass(frozen=True)
class Datagram:
    """A parsed RSI datagram.

    Attributes:
        root: ``Rob`` or ``Sen``.
        type: The Type attribute.
        ipoc: The IPOC.
        values: Field values keyed ``Element.attr`` / ``Element``: float when
            numeric, else the raw string.
    """

    root: str
    type: str
    ipoc: int
    values: dict

    def number(self, key: str) -> float:
        """A finite numeric field.

        Raises:
            MalformedDatagram: Missing, non-numeric or non-finite.
        """
        value = self.values.get(key)
        if not isinstance(value, float) or not math.isfinite(value):
            raise MalformedDatagram(f'<{self.root}> field {key!r} is missing or not a finite number '
                                    f'(got {value!r})')
        return value

    def numbers(self, element: str, axes: tuple[str, ...]) -> tuple[float, ...] | None:
        """The numeric attributes ``axes`` of ``element``, or None when the element is absent.

        Raises:
            MalformedDatagram: The element is present but an attribute is missing or invalid.
        """
        if f'{element}.{axes[0]}' not in self.values:
            return None
        return tuple(self.number(f'{element}.{a}') for a in axes)


_ROOT_RE = re.compile(r'\s*<(Rob|Sen)\s+Type="([^"<>]*)"\s*>(.*)</\1>\s*\Z', re.S)
# The whole body must be a sequence of empty elements with attributes or text elements.
_BODY_RE = re.compile(r'(?:\s*(?:<\w+(?:\s+\w+="[^"<>]*")*\s*/>|<(\w+)>[^<]*</\1>))*\s*\Z')
_EMPTY_RE = re.compile(r'<(\w+)((?:\s+\w+="[^"<>]*")*)\s*/>')
_TEXT_RE = re.compile(r'<(\w+)>([^<]*)</\1>')
_ATTR_RE = re.compile(r'(\w+)="([^"]*)"')
_MAX_DATAGRAM = 8192


def _value(text: str):
    try:
        return float(text)
    except ValueError:
        return text


_ELEMENT_RES: dict[str, re.Pattern] = {}


def _element_re(name: str) -> re.Pattern:
    pattern = _ELEMENT_RES.get(name)
    if pattern is None:
        pattern = re.compile(rf'<{name}((?:\s+\w+="[^"<>]*")*)\s*/>|<{name}>([^<]*)</{name}>')
        _ELEMENT_RES[name] = pattern
    return pattern


def parse_datagram(data: bytes, expect_root: str | None = None,
                   elements: tuple[str, ...] | None = None) -> Datagram:
    """Parse one RSI datagram strictly.

    Args:
        data: The UDP payload.
        expect_root: ``Rob`` or ``Sen`` to require that root, None for either.
        elements: Extract only these elements (the whole document is still
            validated); None for all. The bridge reads RIst, RSol and Delay only.

    Returns:
        The datagram.

    Raises:
        MalformedDatagram: Not ASCII, not a single well-formed ``<Rob>``/``<Sen>``
            document of RSI shape, no integer IPOC, or too long.
    """
    if len(data) > _MAX_DATAGRAM:
        raise MalformedDatagram(f'datagram of {len(data)} bytes is longer than {_MAX_DATAGRAM}')
    try:
        text = data.decode('ascii')
    except UnicodeDecodeError as exc:
        raise MalformedDatagram(f'datagram is not ASCII: {exc}') from exc
    root = _ROOT_RE.match(text)
    if root is None:
        raise MalformedDatagram(f'not an RSI <Rob>/<Sen> document: {text[:60]!r}')
    root_name, type_, body = root.group(1), root.group(2), root.group(3)
    if expect_root is not None and root_name != expect_root:
        raise MalformedDatagram(f'expected <{expect_root}>, got <{root_name}>')
    if _BODY_RE.match(body) is None:
        raise MalformedDatagram(f'<{root_name}>: the body is not a sequence of RSI elements: '
                                f'{body[:60]!r}')
    values: dict = {}
    if elements is None:
        for name, attributes in _EMPTY_RE.findall(body):
            for attribute, text_value in _ATTR_RE.findall(attributes):
                values[f'{name}.{attribute}'] = _value(text_value)
        for name, text_value in _TEXT_RE.findall(body):
            values[name] = _value(text_value)
    else:
        for name in elements + ('IPOC',):
            match = _element_re(name).search(body)
            if match is None:
                continue
            if match.group(2) is not None:
                values[name] = _value(match.group(2))
            else:
                for attribute, text_value in _ATTR_RE.findall(match.group(1)):
                    values[f'{name}.{attribute}'] = _value(text_value)
    ipoc_text = values.pop('IPOC', None)
    if not isinstance(ipoc_text, float) or not ipoc_text.is_integer() or ipoc_text < 0:
        raise MalformedDatagram(f'<{root_name}> has no valid IPOC (got {ipoc_text!r})')
    return Datagram(root_name, type_, int(ipoc_text), values)


# --- the correction model --------------------------------------------------------


def frame_to_rp(frame: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """A KUKA frame (X, Y, Z mm, A, B, C deg) to (rotation 3x3, position mm)."""
    return kuka_abc_to_matrix(frame[3], frame[4], frame[5]), np.array(frame[:3], dtype=float)


def rp_to_frame(rotation: np.ndarray, position_mm: np.ndarray) -> tuple[float, ...]:
    """(rotation 3x3, position mm) to a KUKA frame (X, Y, Z mm, A, B, C deg)."""
    a, b, c = matrix_to_kuka_abc(rotation)
    return float(position_mm[0]), float(position_mm[1]), float(position_mm[2]), a, b, c


def correction_between(from_rotation: np.ndarray, from_position_mm: np.ndarray,
                       to_rotation: np.ndarray, to_position_mm: np.ndarray) -> tuple[float, ...]:
    """The RKorr that moves a pose to another: ``(dX, dY, dZ, A, B, C)``, base frame, mm/deg.

    Args:
        from_rotation: Rotation of the pose corrected from (base).
        from_position_mm: Its position, mm.
        to_rotation: Rotation of the pose wanted.
        to_position_mm: Its position, mm.
    """
    d = np.asarray(to_position_mm, dtype=float) - from_position_mm
    a, b, c = matrix_to_kuka_abc(to_rotation @ from_rotation.T)
    return float(d[0]), float(d[1]), float(d[2]), a, b, c


def apply_correction(rotation: np.ndarray, position_mm: np.ndarray,
                     correction: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Apply an RKorr ``(dX, dY, dZ, A, B, C)`` (mm/deg, base) to a pose.

    Args:
        rotation: Rotation of the pose (base).
        position_mm: Position, mm.
        correction: The correction.

    Returns:
        (rotation, position_mm) of the corrected pose.
    """
    rc = kuka_abc_to_matrix(correction[3], correction[4], correction[5])
    return rc @ rotation, np.asarray(position_mm, dtype=float) + np.array(correction[:3], dtype=float)
