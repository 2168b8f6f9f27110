"""GS1 identities from EPC hex, and the keys a user may name an item by (no database)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st
from shelfscan.epcs.gs1 import Gs1Identity, ItemKey, decode_epc, normalize_gtin, parse_key
from shelfscan.errors import InputError, NotFoundError

#: TDS 2.1's worked examples and the decodes other decoders agree on.
DECODED = {
    "3074257BF7194E4000001A85": Gs1Identity(
        "sgtin-96",
        "urn:epc:id:sgtin:0614141.812345.6789",
        "(01)80614141123458(21)6789",
        "80614141123458",
        "6789",
    ),
    "36300001DB011169E5E5A70EC000000000000000000000000000": Gs1Identity(
        "sgtin-198",
        "urn:epc:id:sgtin:00000950.01093.Serial",
        "(01)00000095010939(21)Serial",
        "00000095010939",
        "Serial",
    ),
    "3674257BF6B7A659B2C2BF100000000000000000000000000000": Gs1Identity(
        "sgtin-198",
        "urn:epc:id:sgtin:0614141.712345.32a%2Fb",
        "(01)70614141123451(21)32a/b",
        "70614141123451",
        "32a/b",
    ),
    "3174257BF4499602D2000000": Gs1Identity(
        "sscc-96", "urn:epc:id:sscc:0614141.1234567890", "(00)106141412345678908", None, None
    ),
    "3374257BF40C0E400000162E": Gs1Identity(
        "grai-96", "urn:epc:id:grai:0614141.12345.5678", "(8003)006141411234525678", None, "5678"
    ),
    "3474257BF4000000000001E2": Gs1Identity(
        "giai-96", "urn:epc:id:giai:0614141.482", "(8004)0614141482", None, None
    ),
    "3976451FD46072CD9615F8800000000000000000000000000000": Gs1Identity(
        "sgln-195", "urn:epc:id:sgln:9521141.12345.32a%2Fb", "(414)9521141123454(254)32a/b", None, None
    ),
    # the GTIN a decoder with a check-digit bug got wrong (a known bug of another library)
    "3036142C8C008F8000053244": Gs1Identity(
        "sgtin-96",
        "urn:epc:id:sgtin:8719139.000574.340548",
        "(01)08719139005740(21)340548",
        "08719139005740",
        "340548",
    ),
}


@pytest.mark.parametrize("epc", list(DECODED))
def test_tds_examples_decode_to_their_identity_in_either_case(epc):
    assert decode_epc(epc) == DECODED[epc]
    assert decode_epc(epc.lower()) == DECODED[epc]


def test_a_fixed_length_scheme_padded_with_zero_words_decodes_and_with_other_bits_does_not():
    assert decode_epc("3074257BF7194E4000001A85" + "0000") == DECODED["3074257BF7194E4000001A85"]
    # a 112-bit factory EPC that happens to start with the SGTIN-96 header
    assert decode_epc("3000E2009A9040060AF000000372") is None
    assert decode_epc("3074257BF7194E4000001A8") is None  # 92 bits: too short for SGTIN-96


@pytest.mark.parametrize(
    "epc",
    [
        "E28011606000020912345678",
        "E2800000000000000000000001",
        "00",
        "30",
        "3D74257BF400000000000000",
        "LOCEIN",
    ],
)
def test_epcs_that_encode_no_gs1_identity_are_none_not_errors(epc):
    assert decode_epc(epc) is None


@given(st.text(alphabet="0123456789ABCDEF", min_size=1, max_size=64))
def test_any_hex_decodes_or_is_none_and_never_raises(epc):
    identity = decode_epc(epc)
    if identity is not None:
        assert identity.epc_uri.startswith("urn:epc:id:") and len(identity.epc_uri) <= 160


@pytest.mark.parametrize(
    ("key", "expected"),
    [
        ("ITEM-000123", ItemKey("ITEM-000123")),
        ("3074257bf7194e4000001a85", ItemKey("3074257bf7194e4000001a85")),
        (
            "urn:epc:id:sgtin:0614141.812345.6789",
            ItemKey("urn:epc:id:sgtin:0614141.812345.6789", epc_uri="urn:epc:id:sgtin:0614141.812345.6789"),
        ),
        (
            "urn:epc:tag:sgtin-96:3.0614141.812345.6789",
            ItemKey(
                "urn:epc:tag:sgtin-96:3.0614141.812345.6789", epc_uri="urn:epc:id:sgtin:0614141.812345.6789"
            ),
        ),
        (
            "urn:epc:raw:96.x3074257bf7194e4000001a85",
            ItemKey("urn:epc:raw:96.x3074257bf7194e4000001a85", epc_hex="3074257BF7194E4000001A85"),
        ),
        (
            "https://id.gs1.org/01/80614141123458/21/6789",
            ItemKey(
                "https://id.gs1.org/01/80614141123458/21/6789", element_string="(01)80614141123458(21)6789"
            ),
        ),
        # any host and path prefix; a lot (AI 10) and query attributes do not change the instance
        (
            "https://brand.example/dl/01/80614141123458/10/LOT7/21/6789?17=261231",
            ItemKey(
                "https://brand.example/dl/01/80614141123458/10/LOT7/21/6789?17=261231",
                element_string="(01)80614141123458(21)6789",
            ),
        ),
        # a GTIN-13 in the path is the same GTIN-14
        (
            "https://id.gs1.org/01/0614141123452/21/A%2FB",
            ItemKey(
                "https://id.gs1.org/01/0614141123452/21/A%2FB", element_string="(01)00614141123452(21)A/B"
            ),
        ),
        (
            "https://id.gs1.org/00/106141412345678908",
            ItemKey("https://id.gs1.org/00/106141412345678908", element_string="(00)106141412345678908"),
        ),
        (
            "https://id.gs1.org/8003/006141411234525678",
            ItemKey("https://id.gs1.org/8003/006141411234525678", element_string="(8003)006141411234525678"),
        ),
        (
            "https://id.gs1.org/8004/0614141482",
            ItemKey("https://id.gs1.org/8004/0614141482", element_string="(8004)0614141482"),
        ),
    ],
)
def test_keys_are_read_as_item_ids_hex_epc_uris_or_digital_links(key, expected):
    assert parse_key(key) == expected


@pytest.mark.parametrize(
    ("key", "says"),
    [
        ("urn:epc:id:sgtin:0614141.812345", "not a valid EPC pure identity URI"),
        ("urn:epc:tag:sgtin-96:3.0614141", "not a valid EPC tag URI"),
        ("urn:epc:raw:96.xZZ", "urn:epc:raw:<bits>.x<hex>"),
        ("https://id.gs1.org/01/80614141123458", "names the product GTIN 80614141123458, not one item"),
        ("https://id.gs1.org/01/80614141123457/21/1", "check digit"),
        ("https://example.com/no/keys/here", "not a GS1 Digital Link URI"),
    ],
)
def test_malformed_uris_and_product_links_say_what_is_wrong(key, says):
    with pytest.raises(InputError) as error:
        parse_key(key)
    assert says in error.value.message and key in error.value.message


def test_gtins_of_any_length_become_gtin_14_and_bad_ones_are_refused():
    assert normalize_gtin("80614141123458") == "80614141123458"
    assert normalize_gtin("0614141123452") == "00614141123452"
    assert normalize_gtin("614141123452") == "00614141123452"
    for bad, error, says in (
        ("12345", InputError, "8, 12, 13 or 14 digits"),
        ("8061414112345X", InputError, "digits"),
        ("80614141123457", NotFoundError, "names no product: Invalid GTIN check digit"),
    ):
        with pytest.raises(error) as raised:
            normalize_gtin(bad)
        assert says in raised.value.message and raised.value.message.startswith("gtin:")


@given(
    st.one_of(
        st.text(max_size=80),
        st.builds(
            lambda p, t: p + t,
            st.sampled_from(["urn:epc:id:", "urn:epc:tag:", "urn:epc:raw:", "https://"]),
            st.text(max_size=60),
        ),
    )
)
def test_any_key_is_read_or_refused_with_an_input_error(key):
    try:
        parse_key(key)
    except InputError as error:
        assert error.message.startswith("key ")
