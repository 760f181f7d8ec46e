# ruff: noqa: UP031  (%-formatting: the one string formatting every MicroPython build has)
# FLUXGALVO reference controller: the hardware of one board.
#
# MicroPython on a Raspberry Pi Pico (RP2040).  Everything that touches a pin lives in
# this file; main.py (the protocol) only calls Board.write_angles, Board.pulse_markers,
# Board.link and the clock functions below.  The wiring and the analogue stage are in
# docs/hardware.md (diagram: docs/hardware/wiring.svg, made by docs/hardware/wiring.py).
#
# Board
#   Raspberry Pi Pico (RP2040, 3.3 V logic), USB-powered.
#   DAC8552 dual 16-bit SPI DAC, AVDD = 3.3 V, VREF = 2.5 V (REF5025): outputs 0..VREF.
#   One OPA2277-class dual op-amp per axis pair on +/-15 V rails: a buffered VREF/2 and a
#   difference amplifier of gain R2/R1 = 16.0k/2.00k = 8:
#       V_out = 8 * (V_dac - VREF/2)  ->  -10.0 V .. +10.0 V (full scale 20 V)
#   Thorlabs GVS012 driver boards, input scale jumper at 0.8 V per mechanical degree
#   (GVS0x2 manual: 0.5, 0.8 or 1 V/deg selectable): +/-10 V = +/-12.5 deg mechanical.
#
# Transfer (code c of 2^16, angle theta in mechanical degrees as the protocol sends):
#   V_dac = VREF * c / 65536
#   V_out = GAIN * (V_dac - VREF/2) = FULL_SCALE_V * (c / 65536 - 1/2)
#   theta = SIGN * V_out / V_PER_DEG
#   c     = 32768 + round(SIGN * theta * V_PER_DEG * 65536 / FULL_SCALE_V), 0..65535
#   one code = 20 V / 65536 / 0.8 V/deg = 3.8e-4 deg
#
# Pins (GPn numbers of the Pico)
#   GP0  UART0 TX  -> host serial adapter RX   (3.3 V TTL USB-serial cable, 115200 8N1)
#   GP1  UART0 RX  <- host serial adapter TX
#   GP17 DAC SYNC  (active-low frame select of the DAC8552, pin 8)
#   GP18 SPI0 SCK  -> DAC8552 SCLK (pin 7)
#   GP19 SPI0 TX   -> DAC8552 DIN (pin 6)
#   GP14 PIXEL marker out -> buffer -> PicoHarp marker input M2
#   GP15 LINE marker out  -> buffer -> PicoHarp marker input M4

from machine import SPI, UART, Pin, mem32

try:  # MicroPython
    from time import sleep_us, ticks_add, ticks_diff, ticks_us
except ImportError:  # CPython test harness: a stub utime module provides the same
    from utime import sleep_us, ticks_add, ticks_diff, ticks_us

__all__ = [
    "Board",
    "angle_to_code",
    "code_to_angle",
    "dac_frames",
    "sleep_us",
    "ticks_add",
    "ticks_diff",
    "ticks_us",
]

# --- identity and link -----------------------------------------------------------------
MODEL = "PICO-DAC8552"
SERIAL = "0001"
UART_ID = 0
UART_TX_PIN = 0
UART_RX_PIN = 1
BAUDRATE = 115200

# --- DAC and analogue stage ---------------------------------------------------------------
SPI_ID = 0
SPI_SCK_PIN = 18
SPI_MOSI_PIN = 19
SPI_MISO_PIN = 16  # unused by the DAC8552 (it has no data output); SPI0 wants one
DAC_SYNC_PIN = 17
SPI_BAUDRATE = 10_000_000  # the DAC8552 takes up to 30 MHz
DAC_BITS = 16
VREF_V = 2.5
STAGE_GAIN = 8.0  # R2/R1 = 16.0 k / 2.00 k
FULL_SCALE_V = STAGE_GAIN * VREF_V  # 20 V: -10 V at code 0, +10 V at code 65536
V_PER_DEG = 0.8  # the GVS012's input scale jumper (0.5, 0.8 or 1.0 V/deg)
SIGN_X = 1  # -1 flips an axis wired the other way round (positive = counter-clockwise)
SIGN_Y = 1
LIMITS_DEG = (-10.0, 10.0, -10.0, 10.0)  # reported by LIM?; within +/-12.5 deg at 0.8 V/deg

# DAC8552 control bytes (datasheet, "DAC8552 data input register"): bit 5 LDB, bit 4 LDA,
# bit 2 buffer select (0 = A, 1 = B), bits 1..0 power-down (00 = normal).
DAC_WRITE_A = 0x00  # store in buffer A, load nothing
DAC_WRITE_B_LOAD_BOTH = 0x34  # store in buffer B, load DAC A and DAC B together

# --- settling (the GVS012 servo does the motion; the firmware waits this long) ---------
SETTLE_BASE_US = 1000
SETTLE_PER_DEG_US = 500

# --- markers ------------------------------------------------------------------------------
PIXEL_MARKER_PIN = 14
LINE_MARKER_PIN = 15
MARKER_WIDTH_US = 10
SIO_BASE = 0xD0000000  # RP2040 single-cycle IO: GPIO_OUT_SET / GPIO_OUT_CLR
GPIO_OUT_SET = SIO_BASE + 0x014
GPIO_OUT_CLR = SIO_BASE + 0x018

CODE_MAX = (1 << DAC_BITS) - 1
CODE_MID = 1 << (DAC_BITS - 1)
_CODES_PER_DEG = V_PER_DEG * (1 << DAC_BITS) / FULL_SCALE_V  # 2621.44 at 0.8 V/deg


def angle_to_code(theta_deg, sign=1):
    """DAC code (0..65535) that puts mechanical angle ``theta_deg`` on a GVS012 input."""
    c = CODE_MID + int(round(sign * theta_deg * _CODES_PER_DEG))
    if c < 0:
        return 0
    if c > CODE_MAX:
        return CODE_MAX
    return c


def code_to_angle(code, sign=1):
    """Mechanical angle (degrees) that DAC code ``code`` commands."""
    return sign * (code - CODE_MID) / _CODES_PER_DEG


def dac_frames(code_x, code_y):
    """The two 24-bit DAC8552 frames that load X (channel A) and Y (channel B) at once."""
    return (
        bytes((DAC_WRITE_A, code_x >> 8, code_x & 0xFF)),
        bytes((DAC_WRITE_B_LOAD_BOTH, code_y >> 8, code_y & 0xFF)),
    )


def _check_limits():
    reach = code_to_angle(CODE_MAX)
    for v in LIMITS_DEG:
        if not -reach <= v <= reach:
            raise ValueError("LIMITS_DEG beyond the DAC's +/-%.4f deg" % reach)


class Board:
    """The pins of the controller: the DAC, the marker outputs and the serial link."""

    def __init__(self):
        _check_limits()
        self.sync = Pin(DAC_SYNC_PIN, Pin.OUT, value=1)
        self.spi = SPI(
            SPI_ID,
            baudrate=SPI_BAUDRATE,
            polarity=0,
            phase=1,  # the DAC8552 samples DIN on the falling SCLK edge
            bits=8,
            firstbit=SPI.MSB,
            sck=Pin(SPI_SCK_PIN),
            mosi=Pin(SPI_MOSI_PIN),
            miso=Pin(SPI_MISO_PIN),
        )
        self.pixel_pin = Pin(PIXEL_MARKER_PIN, Pin.OUT, value=0)
        self.line_pin = Pin(LINE_MARKER_PIN, Pin.OUT, value=0)
        self.link = UART(
            UART_ID,
            baudrate=BAUDRATE,
            bits=8,
            parity=None,
            stop=1,
            tx=Pin(UART_TX_PIN),
            rx=Pin(UART_RX_PIN),
            timeout=0,
        )
        self.codes = (CODE_MID, CODE_MID)

    def write_angles(self, x_deg, y_deg):
        """Command both axes: two DAC frames, the outputs change together on the second."""
        cx, cy = angle_to_code(x_deg, SIGN_X), angle_to_code(y_deg, SIGN_Y)
        for f in dac_frames(cx, cy):
            self.sync.value(0)
            self.spi.write(f)
            self.sync.value(1)
        self.codes = (cx, cy)

    def pulse_markers(self, line_start):
        """One TTL pulse on the pixel line (and on the line line at a line start).

        Both edges of both pins are one register write, so the TDC records a pixel and
        a line marker that start together as one marker record with both bits.
        """
        mask = 1 << PIXEL_MARKER_PIN
        if line_start:
            mask |= 1 << LINE_MARKER_PIN
        mem32[GPIO_OUT_SET] = mask
        sleep_us(MARKER_WIDTH_US)
        mem32[GPIO_OUT_CLR] = mask
