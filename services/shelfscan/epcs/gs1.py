"""GS1 identities of EPCs: what a warehouse system calls the tag (GTIN and serial, SSCC, GRAI, ...).

An EPC's raw hex is what the reader saw and stays authoritative; when its bits are a binary
encoding of the GS1 EPC Tag Data Standard (TDS 2.x: SGTIN, SSCC, SGLN, GRAI, GIAI, GSRN, GDTI,
SGCN, ITIP, CPI, GID, ADI, USDOD, ...), :func:`decode_epc` names its pure identity. The decoding
itself is the maintained `epcpy` library's (docs/gs1.md says why that one); this module only
decides what counts as a decode and what is kept of it. Anything else (a chip's factory EPC, a
private numbering) is simply not a GS1 identity: ``None``, never an error.

Keys a user may give for an item are read here too (:func:`parse_key`): an EPC pure identity,
tag or raw URI (TDS) and a GS1 Digital Link URI (parsed by `biip`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache
from urllib.parse import unquote

from shelfscan.errors import InputError, NotFoundError

#: Column widths of the decoded fields in ``epcs``; a decode that would not fit is not kept
#: (the longest TDS identities, GIAI-202 and SGTIN-198 with every character escaped, fit).
EPC_URI_CHARS = 160
ELEMENT_STRING_CHARS = 96
SERIAL_CHARS = 64
SCHEME_CHARS = 16

#: Pure identity schemes whose last URI component is the serial (TDS URI grammar: sgtin
#: ``...ItemRefAndIndicator.SerialNumber``, grai ``...AssetType.SerialNumber``, gdti, sgcn, cpi and
#: itip likewise). SSCC and GIAI have none: the whole key is the instance.
_SERIAL_LAST = frozenset({"sgtin", "grai", "gdti", "sgcn", "cpi", "itip"})

_CODING_BITS = re.compile(r"-(\d+)$")
_HEX = re.compile(r"[0-9A-Fa-f]+")
#: ASCII digits only (``str.isdigit`` takes any script's digits).
_DIGITS = re.compile(r"[0-9]+")


@dataclass(frozen=True)
class Gs1Identity:
    """What an EPC's bits say under TDS.

    ``scheme`` is the binary coding scheme (``sgtin-96``), ``epc_uri`` the pure identity URI
    (``urn:epc:id:sgtin:0614141.812345.6789``), ``element_string`` the GS1 element string of keyed
    schemes (``(01)80614141123458(21)6789``), ``gtin`` the GTIN-14 of an SGTIN and ``serial`` the
    serial component where the scheme has one (unescaped).
    """

    scheme: str
    epc_uri: str
    element_string: str | None
    gtin: str | None
    serial: str | None


@cache
def _coding_scheme_of_header() -> dict[str, tuple[str, int | None]]:
    """``{header hex: (coding scheme name, its bit length or None for variable length)}``, from
    the header tables of every scheme epcpy can decode from binary. Built on first use, so a
    process that decodes nothing never imports epcpy."""
    import epcpy.epc_schemes as schemes
    from epcpy.epc_schemes.base_scheme import TagEncodable

    table: dict[str, tuple[str, int | None]] = {}
    for name in dir(schemes):
        cls = getattr(schemes, name)
        if not (isinstance(cls, type) and issubclass(cls, TagEncodable)):
            continue
        for header in cls.BinaryHeader:
            coding = cls.BinaryCodingScheme[header.name].value
            bits = _CODING_BITS.search(coding)
            table[f"{int(header.value, 2):02X}"] = (coding, int(bits.group(1)) if bits else None)
    return table


def decode_epc(epc_hex: str) -> Gs1Identity | None:
    """The GS1 identity an EPC's hex encodes, or None when it encodes none.

    TDS binary encodings start with an 8-bit header naming the coding scheme. A fixed-length
    scheme (``sgtin-96``) is accepted in a longer EPC only when the extra bits are zero (the
    padding of a larger EPC memory): a chip serial that merely starts with ``30`` is not an SGTIN.
    """
    coding = _coding_scheme_of_header().get(epc_hex[:2].upper())
    if coding is None or not _HEX.fullmatch(epc_hex):
        return None
    scheme, bits = coding
    if bits is not None:
        total_bits = 4 * len(epc_hex)
        if total_bits < bits or int(epc_hex, 16) & ((1 << (total_bits - bits)) - 1):
            return None
    from epcpy import hex_to_tag_encodable
    from epcpy.epc_schemes import SGTIN
    from epcpy.epc_schemes.base_scheme import GS1Element

    try:
        decoded = hex_to_tag_encodable(epc_hex)
        element = decoded.gs1_element_string() if isinstance(decoded, GS1Element) else None
        gtin = decoded.gs1_key() if isinstance(decoded, SGTIN) else None
    except Exception:  # epcpy raises ConvertException, ValueError, ... on bits no scheme accepts
        return None
    identity = Gs1Identity(
        scheme=scheme,
        epc_uri=decoded.epc_uri,
        element_string=element,
        gtin=gtin,
        serial=_serial(decoded.epc_uri),
    )
    return identity if _fits(identity) else None


def _serial(epc_uri: str) -> str | None:
    kind, _, value = epc_uri.removeprefix("urn:epc:id:").partition(":")
    if kind not in _SERIAL_LAST:
        return None
    return unquote(value.rsplit(".", 1)[-1])


def _fits(identity: Gs1Identity) -> bool:
    return (
        len(identity.scheme) <= SCHEME_CHARS
        and len(identity.epc_uri) <= EPC_URI_CHARS
        and len(identity.element_string or "") <= ELEMENT_STRING_CHARS
        and len(identity.serial or "") <= SERIAL_CHARS
    )


@dataclass(frozen=True)
class ItemKey:
    """A key a user gave for an item or tag, read: at most one of the fields is set.

    ``epc_hex`` for a raw URI, ``epc_uri`` for a pure identity or tag URI, ``element_string`` for a
    Digital Link naming one instance; ``text`` is the key as given when it is none of those (an item
    id, or an EPC in hex).
    """

    text: str
    epc_hex: str | None = None
    epc_uri: str | None = None
    element_string: str | None = None


#: Digital Link primary keys and the qualifier that, with them, names one instance as the TDS
#: element string does (GS1 Digital Link's key qualifiers; TDS's element strings): a GTIN needs its serial
#: (AI 21), a GLN its extension (AI 254), an ITIP its serial, a CPI its serial (AI 8011).
_INSTANCE_QUALIFIER = {"01": "21", "414": "254", "8006": "21", "8010": "8011"}
#: Keys that name one instance by themselves.
_INSTANCE_KEYS = frozenset({"00", "253", "255", "8003", "8004", "8017", "8018"})

_RAW_URI = re.compile(r"urn:epc:raw:(\d+)\.x([0-9A-Fa-f]+)")


def parse_key(key: str) -> ItemKey:
    """Read an item key: an EPC URI (``urn:epc:id:``, ``urn:epc:tag:``, ``urn:epc:raw:``), a GS1
    Digital Link URI (``http(s)://<any host>/01/<GTIN>/21/<serial>``) or anything else as text.

    Raises :class:`InputError` for a URI of those kinds that is malformed, or a Digital Link that
    names a product or a class (a GTIN without serial) rather than one item.
    """
    from epcpy import epc_pure_identity_to_scheme, tag_uri_to_tag_encodable

    if key.startswith("urn:epc:id:"):
        try:
            return ItemKey(text=key, epc_uri=epc_pure_identity_to_scheme(key).epc_uri)
        except Exception as exc:  # epcpy's ConvertException and the like
            raise InputError(f"key {key!r}: not a valid EPC pure identity URI ({exc})") from None
    if key.startswith("urn:epc:tag:"):
        try:
            return ItemKey(text=key, epc_uri=tag_uri_to_tag_encodable(key).epc_uri)
        except Exception as exc:
            raise InputError(f"key {key!r}: not a valid EPC tag URI ({exc})") from None
    if key.startswith("urn:epc:raw:"):
        raw = _RAW_URI.fullmatch(key)
        if raw is None:
            raise InputError(f"key {key!r}: an EPC raw URI is urn:epc:raw:<bits>.x<hex>")
        return ItemKey(text=key, epc_hex=raw.group(2).upper())
    if key.startswith(("https://", "http://")):
        return ItemKey(text=key, element_string=_digital_link_instance(key))
    return ItemKey(text=key)


def _digital_link_instance(uri: str) -> str:
    from biip import ParseError
    from biip.gs1_digital_link_uris import GS1DigitalLinkURI

    try:
        elements = GS1DigitalLinkURI.parse(uri).element_strings
    except (ParseError, ValueError) as exc:  # ValueError: urllib on a malformed host
        raise InputError(f"key {uri!r}: not a GS1 Digital Link URI ({exc})") from None
    for element in elements:
        error = element.gtin_error or element.sscc_error or element.gln_error
        if error:
            raise InputError(f"key {uri!r}: {error}")
    values = {e.ai.ai: e.value for e in elements}
    primary = elements[0].ai.ai
    qualifier = _INSTANCE_QUALIFIER.get(primary)
    if qualifier is not None and qualifier in values:
        return f"({primary}){values[primary]}({qualifier}){values[qualifier]}"
    if primary in _INSTANCE_KEYS or primary == "414":
        return f"({primary}){values[primary]}"
    if primary == "01":
        raise InputError(
            f"key {uri!r}: names the product GTIN {values['01']}, not one item (no serial, AI 21); "
            f"list its units with gtin={values['01']}"
        )
    raise InputError(f"key {uri!r}: the GS1 key AI {primary} does not name one tagged item")


def normalize_gtin(value: str) -> str:
    """A GTIN-8, -12, -13 or -14 as the GTIN-14 the EPC table holds; its check digit verified.

    Not 8, 12, 13 or 14 digits is bad input (:class:`InputError`); the right length with a wrong
    check digit names no product there can be (:class:`NotFoundError`, a 404 like any unknown key).
    """
    from biip import ParseError
    from biip.gtin import Gtin

    text = value.strip()
    if not _DIGITS.fullmatch(text) or len(text) not in (8, 12, 13, 14):
        raise InputError(f"gtin: {value!r} is not a GTIN (8, 12, 13 or 14 digits)")
    try:
        return Gtin.parse(text).as_gtin_14()
    except ParseError as exc:
        raise NotFoundError(f"gtin: {value!r} names no product: {exc}") from None


#: Longest GS1 location identifier kept for a site or slot (``sites.gln``, ``slots.gln``).
LOCATION_CHARS = 128


def normalize_location(value: str) -> str:
    """A site's or slot's GS1 location as the URI EPCIS names it by.

    Takes a GLN (13 digits, check digit verified: becomes ``https://id.gs1.org/414/<GLN>``), an
    SGLN pure identity URI (``urn:epc:id:sgln:0614141.12345.A1``, kept as given) or a GS1 Digital
    Link of a GLN with an optional extension (``.../414/<GLN>/254/<ext>``, made canonical).
    ValueError says what is wrong.
    """
    from biip import ParseError
    from biip.gln import Gln
    from biip.gs1_digital_link_uris import GS1DigitalLinkURI
    from epcpy import epc_pure_identity_to_scheme

    text = value.strip()
    if _DIGITS.fullmatch(text):
        if len(text) != 13:
            raise ValueError(f"{value!r} is not a GLN (13 digits)")
        try:
            return f"https://id.gs1.org/414/{Gln.parse(text).value}"
        except ParseError as exc:
            raise ValueError(f"{value!r}: {exc}") from None
    if text.startswith("urn:epc:id:sgln:"):
        try:
            uri = epc_pure_identity_to_scheme(text).epc_uri
        except Exception as exc:  # epcpy's ConvertException
            raise ValueError(f"{value!r} is not a valid SGLN URI ({exc})") from None
    elif text.startswith(("https://", "http://")):
        try:
            link = GS1DigitalLinkURI.parse(text)
        except (ParseError, ValueError) as exc:
            raise ValueError(f"{value!r} is not a GS1 Digital Link URI ({exc})") from None
        if link.element_strings[0].ai.ai != "414":
            raise ValueError(f"{value!r} does not name a location (its key is not a GLN, AI 414)")
        if link.element_strings[0].gln_error:
            raise ValueError(f"{value!r}: {link.element_strings[0].gln_error}")
        uri = link.as_canonical_uri()
    else:
        raise ValueError(f"{value!r} is neither a GLN, an SGLN URI nor a GS1 Digital Link URI")
    if len(uri) > LOCATION_CHARS:
        raise ValueError(f"{value!r} is longer than {LOCATION_CHARS} characters")
    return uri
