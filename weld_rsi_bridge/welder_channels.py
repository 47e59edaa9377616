"""The welder's signals on the RSI channels: which field of which datagram means what.

A power source is wired to the robot controller, and the controller's RSI
signal flow puts its signals into the datagrams: arc on, gas, wire inch and
the touch-sensing voltage go from the PC to the robot (RECEIVE fields of the
reply, a bit of a LONG word such as ``DiO`` or a BOOL field), and so do the
set-points (DOUBLE fields, in engineering units: the signal flow scales them
to the power source's analog inputs). Arc established, process ready and wire
touch come back in the robot's datagram (SEND fields). A channel file says
which field (and bit) carries each signal and whether it is active high or
low; the bridge writes and reads the PC's side through it, and the simulated
cell the robot's side, so the simulated path is the real one.

File format (YAML)::

    outputs:                        # PC -> robot: RECEIVE fields
      arc_on:      {field: DiO, bit: 0}
      gas:         {field: DiO, bit: 1}
      wire_inch:   {field: DiO, bit: 2}
      touch_sense: {field: DiO, bit: 3}
    setpoints:                      # PC -> robot: RECEIVE DOUBLE fields
      wire_feed_m_min: Weld.WFS
      current_a: Weld.I
      voltage_v: Weld.U
    inputs:                         # robot -> PC: SEND fields
      arc_established: {field: Digin.i1}
      process_ready:   {field: Digin.i2, active: low}
      wire_touch:      {field: Digin.i3}

``arc_on`` and ``arc_established`` are required; the other signals may be
left out (a power source without them). ``active`` is ``high`` (default) or
``low``; ``bit`` is given for a field that packs several signals into a word.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from weld_rsi_bridge.errors import RsiConfigError
from weld_rsi_bridge.protocol import RsiConfig, field_key

OUTPUT_SIGNALS = ('arc_on', 'gas', 'wire_inch', 'touch_sense')
INPUT_SIGNALS = ('arc_established', 'process_ready', 'wire_touch')
SETPOINTS = ('wire_feed_m_min', 'current_a', 'voltage_v')
_REQUIRED = ('arc_on', 'arc_established')


@dataclass(frozen=True)
class Channel:
    """One digital signal: a datagram field, the bit in it, and its polarity.

    Attributes:
        field: The field's flat key (``DiO``, ``Digin.i1``: element.attribute).
        bit: Bit of a word field; None for a field that is the signal itself.
        active_high: The signal is on when the bit (or field) is 1.
    """

    field: str
    bit: int | None = None
    active_high: bool = True

    def read(self, value: float) -> bool:
        """The signal from the field's value."""
        raw = (int(value) >> self.bit) & 1 if self.bit is not None else int(value != 0)
        return bool(raw) == self.active_high

    def write(self, word: int, on: bool) -> int:
        """The field's value with the signal set to ``on`` (other bits of the word kept)."""
        raw = on == self.active_high
        if self.bit is None:
            return int(raw)
        mask = 1 << self.bit
        return (word | mask) if raw else (word & ~mask)


@dataclass(frozen=True)
class WelderOutputs:
    """What the PC tells the power source (the robot side decodes the same).

    Attributes:
        arc_on, gas, wire_inch, touch_sense: The digital outputs.
        wire_feed_m_min: Wire feed speed set-point, m/min.
        current_a: Current set-point, A.
        voltage_v: Voltage set-point, V.
    """

    arc_on: bool = False
    gas: bool = False
    wire_inch: bool = False
    touch_sense: bool = False
    wire_feed_m_min: float = 0.0
    current_a: float = 0.0
    voltage_v: float = 0.0


@dataclass(frozen=True)
class WelderInputs:
    """What the power source reports back through the robot.

    Attributes:
        arc_established: The arc burns (current flows).
        process_ready: The power source is ready to weld.
        wire_touch: The touch-sensing voltage collapsed: the wire touches the work.
    """

    arc_established: bool = False
    process_ready: bool = False
    wire_touch: bool = False


NO_OUTPUTS = WelderOutputs()
NO_INPUTS = WelderInputs()


@dataclass(frozen=True)
class WelderChannels:
    """The channel map (see the module docstring).

    Attributes:
        outputs: Output signal name -> channel (RECEIVE fields).
        setpoints: Set-point name -> RECEIVE field key.
        inputs: Input signal name -> channel (SEND fields).
    """

    outputs: dict[str, Channel]
    setpoints: dict[str, str]
    inputs: dict[str, Channel]

    @property
    def output_fields(self) -> tuple[str, ...]:
        """Every RECEIVE field the map writes (words once), in a fixed order."""
        keys = [c.field for c in self.outputs.values()] + list(self.setpoints.values())
        return tuple(dict.fromkeys(keys))

    @property
    def input_fields(self) -> tuple[str, ...]:
        """Every SEND field the map reads (words once), in a fixed order."""
        return tuple(dict.fromkeys(c.field for c in self.inputs.values()))

    def check(self, config: RsiConfig) -> None:
        """Refuse a map whose fields the RSI configuration does not carry.

        Raises:
            RsiConfigError: A field missing from RECEIVE (outputs, set-points) or
                SEND (inputs), or a set-point field that is not DOUBLE.
        """
        receive = {field_key(e, a): t for e, a, t in config.receive_fields()}
        send = {field_key(e, a) for e, a, _ in config.send_fields()}
        for name, channel in self.outputs.items():
            if channel.field not in receive:
                raise RsiConfigError(f'welder output {name!r}: RECEIVE has no {channel.field!r}')
        for name, key in self.setpoints.items():
            if receive.get(key) != 'DOUBLE':
                raise RsiConfigError(f'welder set-point {name!r}: RECEIVE has no DOUBLE '
                                     f'field {key!r}')
        for name, channel in self.inputs.items():
            if channel.field not in send:
                raise RsiConfigError(f'welder input {name!r}: SEND has no {channel.field!r}')

    # --- the PC's side ------------------------------------------------------------

    def encode_outputs(self, outputs: WelderOutputs, words: dict[str, int] | None = None
                       ) -> dict[str, float]:
        """The RECEIVE field values that say ``outputs``.

        Args:
            outputs: The signals and set-points.
            words: Current values of word fields the map shares with other
                signals (their other bits are kept); missing ones start at 0.
        """
        values: dict[str, float] = {}
        for name, channel in self.outputs.items():
            word = int(values.get(channel.field, (words or {}).get(channel.field, 0)))
            values[channel.field] = channel.write(word, getattr(outputs, name))
        for name, key in self.setpoints.items():
            values[key] = float(getattr(outputs, name))
        return values

    def decode_inputs(self, values: dict) -> WelderInputs:
        """The input signals from a robot datagram's values (a missing field reads 0)."""
        return WelderInputs(**{name: channel.read(_number(values.get(channel.field)))
                               for name, channel in self.inputs.items()})

    # --- the robot's side (the simulated cell) ------------------------------------

    def decode_outputs(self, values: dict) -> WelderOutputs:
        """The outputs from a reply's values (what the power source is told)."""
        signals = {name: channel.read(_number(values.get(channel.field)))
                   for name, channel in self.outputs.items()}
        setpoints = {name: _number(values.get(key)) for name, key in self.setpoints.items()}
        return WelderOutputs(**signals, **setpoints)

    def encode_inputs(self, inputs: WelderInputs) -> dict[str, int]:
        """The SEND field values that report ``inputs``."""
        values: dict[str, int] = {}
        for name, channel in self.inputs.items():
            values[channel.field] = channel.write(values.get(channel.field, 0),
                                                  getattr(inputs, name))
        return values


def _number(value) -> float:
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else 0.0


def _channel(name: str, spec, section: str) -> Channel:
    if not isinstance(spec, dict) or not isinstance(spec.get('field'), str) or not spec['field']:
        raise RsiConfigError(f'{section}.{name}: give {{field: <datagram field>}}')
    unknown = set(spec) - {'field', 'bit', 'active'}
    if unknown:
        raise RsiConfigError(f'{section}.{name}: unknown keys {sorted(unknown)}')
    bit = spec.get('bit')
    if bit is not None and (not isinstance(bit, int) or isinstance(bit, bool)
                            or not 0 <= bit <= 31):
        raise RsiConfigError(f'{section}.{name}: bit {bit!r} is not 0..31')
    active = spec.get('active', 'high')
    if active not in ('high', 'low'):
        raise RsiConfigError(f'{section}.{name}: active {active!r} is not high or low')
    return Channel(spec['field'], bit, active == 'high')


def parse_welder_channels(data) -> WelderChannels:
    """Build the map from a parsed channel file (see the module docstring).

    Raises:
        RsiConfigError: Unknown sections or signals, a required signal missing,
            a bad channel, or two signals on the same field and bit.
    """
    if not isinstance(data, dict):
        raise RsiConfigError('the welder channel file is not a mapping')
    unknown = set(data) - {'outputs', 'setpoints', 'inputs'}
    if unknown:
        raise RsiConfigError(f'unknown sections {sorted(unknown)} (outputs, setpoints, inputs)')
    sections = {}
    for section, names in (('outputs', OUTPUT_SIGNALS), ('setpoints', SETPOINTS),
                           ('inputs', INPUT_SIGNALS)):
        entries = data.get(section) or {}
        if not isinstance(entries, dict):
            raise RsiConfigError(f'{section}: not a mapping')
        stray = set(entries) - set(names)
        if stray:
            raise RsiConfigError(f'{section}: unknown signals {sorted(stray)} '
                                 f'(known: {", ".join(names)})')
        sections[section] = entries
    for name in _REQUIRED:
        section = 'outputs' if name in OUTPUT_SIGNALS else 'inputs'
        if name not in sections[section]:
            raise RsiConfigError(f'{section}.{name} is required')
    outputs = {n: _channel(n, s, 'outputs') for n, s in sections['outputs'].items()}
    inputs = {n: _channel(n, s, 'inputs') for n, s in sections['inputs'].items()}
    setpoints = {}
    for name, key in sections['setpoints'].items():
        if not isinstance(key, str) or not key:
            raise RsiConfigError(f'setpoints.{name}: give the RECEIVE field, e.g. Weld.WFS')
        setpoints[name] = key
    for section, channels in (('outputs', outputs), ('inputs', inputs)):
        items = list(channels.items())
        for i, (name, channel) in enumerate(items):
            for other, taken in items[:i]:
                if channel.field == taken.field and (channel.bit is None or taken.bit is None
                                                     or channel.bit == taken.bit):
                    raise RsiConfigError(f'{section}: {name} and {other} share {channel.field}'
                                         + (f' bit {channel.bit}' if channel.bit is not None
                                            else ''))
    if set(setpoints.values()) & {c.field for c in outputs.values()}:
        raise RsiConfigError('a set-point shares a field with a digital output')
    return WelderChannels(outputs, setpoints, inputs)


def load_welder_channels(path: str | Path) -> WelderChannels:
    """Read a channel file.

    Raises:
        RsiConfigError: Unreadable, not YAML, or invalid (the message names the file).
    """
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise RsiConfigError(f'welder channel file {path}: {exc}') from exc
    try:
        return parse_welder_channels(data)
    except RsiConfigError as exc:
        raise RsiConfigError(f'welder channel file {path}: {exc}') from exc
