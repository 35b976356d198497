// gea/limits.hpp: every bound gea checks input against, in one place.
//
// Each is gea's choice (the paper states none): far above GEA's own sizes,
// low enough that a corrupt file or a typo in a config is refused with a
// gea::value_error or gea::format_error naming the bound, before anything is
// allocated. They are constants. The one bound a user may reasonably need to
// move, the largest value a training step may leave in a tokenizer, is a
// field of gea::TokenizerTrainOptions whose default is stated here.
#pragma once

#include <cstddef>
#include <cstdint>


namespace gea {

// ---- Error messages -------------------------------------------------------
/// At most this many bytes of an input are quoted in an error message.
inline constexpr std::size_t max_quote_bytes = 200;

// ---- Files ----------------------------------------------------------------
/// Deepest nesting of arrays and objects accepted in a JSON document (every
/// document gea itself writes nests at most 5 deep).
inline constexpr std::size_t max_json_depth = 64;
/// The largest safetensors header read (the format's reference reader stops
/// at 100 MB too).
inline constexpr std::uint64_t max_safetensors_header_bytes = 100'000'000;
/// The most tensors one safetensors file may hold (GEA's tokenizer
/// checkpoint holds 19).
inline constexpr std::size_t max_safetensors_tensors = 1'000'000;
/// The largest screen side, in pixels, an Android Control record may state.
inline constexpr std::int64_t max_screen_side = std::int64_t(1) << 16;

// ---- Images -----------------------------------------------------------------
/// The largest side, in pixels, an image is resized to (SigLIP's is 384).
inline constexpr int max_image_side = 16384;

// ---- Residual VQ (checked by RvqOptions::validate()) ----------------------
/// Levels Q (GEA: 2).
inline constexpr std::ptrdiff_t max_codebook_levels = 64;
/// Codes per level K (GEA: 512).
inline constexpr std::ptrdiff_t max_codebook_size = std::ptrdiff_t(1) << 20;
/// Code dimension D (GEA: 1024).
inline constexpr std::ptrdiff_t max_codebook_dim = std::ptrdiff_t(1) << 16;
/// Q * K * D, the values of the codebooks (and of the EMA sums); 2^28 floats are 1 GB.
inline constexpr std::int64_t max_codebook_values = std::int64_t(1) << 28;

// ---- Tokenizer (checked by TokenizerConfig::validate(), so by every load) --
/// padded_dim, hidden and latent (GEA: 21, 4096, 1024).
inline constexpr std::ptrdiff_t max_tokenizer_width = std::ptrdiff_t(1) << 16;
/// Linear layers in each of the encoder and decoder (GEA: 4).
inline constexpr std::ptrdiff_t max_tokenizer_layers = 64;
/// Values in the encoder, decoder and codebooks together (GEA: about 77
/// million); 2^30 floats are 4 GB.
inline constexpr std::int64_t max_tokenizer_parameters = std::int64_t(1) << 30;
/// Default bound on a trained value: a training step that would leave a
/// weight, bias or code with |value| above it (or non-finite) is refused.
/// Normalised actions are of order 1, so a value this large means the batch
/// or the learning rate is wrong, not that training is going well.
inline constexpr double max_tokenizer_value = 1e6;

}  // namespace gea
