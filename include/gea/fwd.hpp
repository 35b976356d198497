// gea/fwd.hpp: forward declarations of gea's public classes and their
// aliases, for headers that name a type without needing its definition (as
// nlohmann's json_fwd.hpp). Includes nothing but the standard library.
//
// Convention: a class template on the scalar is FooT<Scalar>; Foo is
// FooT<float>, and FooD is FooT<double> where double serves gradient checks.
#pragma once

namespace gea {

// gea/nn/
template <class Scalar> class MlpT;
using Mlp = MlpT<float>;
using MlpD = MlpT<double>;
class MlpBf16;
template <class Scalar> class LoraLinearT;
using LoraLinear = LoraLinearT<float>;
using LoraLinearD = LoraLinearT<double>;
template <class Scalar> class AdamWT;
using AdamW = AdamWT<float>;
using AdamWD = AdamWT<double>;

// gea/io/
class SafetensorsFile;
class SafetensorsWriter;

// gea/distributed/
class Communicator;
class SingleProcess;

// gea/rvq/
struct RvqOptions;
template <class Scalar> class ResidualVQT;
using ResidualVQ = ResidualVQT<float>;
using ResidualVQD = ResidualVQT<double>;

// gea/tokenizer/
struct Embodiment;
class EmbodimentRegistry;
class Normalizer;
struct TokenMap;
struct TokenizerConfig;
struct TokenizerTrainOptions;
struct TokenizerTrainStats;
template <class Scalar> class TokenizerModelT;
using TokenizerModel = TokenizerModelT<float>;
using TokenizerModelD = TokenizerModelT<double>;
template <class Scalar> class ActionBatchT;
using ActionBatch = ActionBatchT<float>;
using ActionBatchD = ActionBatchT<double>;
template <class Scalar> class ActionTokenizerT;
using ActionTokenizer = ActionTokenizerT<float>;
using ActionTokenizerD = ActionTokenizerT<double>;
class TokenizerDecoderBf16;

// gea/prompt/
struct Domain;
class DomainTable;
class PromptFormatter;
class SequenceBuilder;
class MixtureSampler;
class SpanSampler;

// gea/gui/
struct TapGrid;
struct UiAction;
class StepAccuracy;

// gea/vision/
template <class Scalar> class BilinearTokenPoolT;
using BilinearTokenPool = BilinearTokenPoolT<float>;
using BilinearTokenPoolD = BilinearTokenPoolT<double>;

// gea/rl/
class AllowedTokens;
class RowSets;
class StepTokens;
template <class Scalar> struct GaeResultT;
using GaeResult = GaeResultT<float>;
using GaeResultD = GaeResultT<double>;
template <class Scalar> class TokenPolicyHeadT;
using TokenPolicyHead = TokenPolicyHeadT<float>;
using TokenPolicyHeadD = TokenPolicyHeadT<double>;
template <class Scalar> struct PpoBatchT;
using PpoBatch = PpoBatchT<float>;
using PpoBatchD = PpoBatchT<double>;
template <class Scalar> struct PpoBatchBuffersT;
using PpoBatchBuffers = PpoBatchBuffersT<float>;
using PpoBatchBuffersD = PpoBatchBuffersT<double>;
struct PpoLossWorkspace;
template <class Scalar> struct PpoResultT;
using PpoResult = PpoResultT<float>;
using PpoResultD = PpoResultT<double>;
template <class Scalar> class PopArtT;
using PopArt = PopArtT<float>;
using PopArtD = PopArtT<double>;
template <class Scalar> class MultiTaskPopArtT;
using MultiTaskPopArt = MultiTaskPopArtT<float>;
using MultiTaskPopArtD = MultiTaskPopArtT<double>;
struct PopArtStats;
template <class Scalar> class SftLossT;
using SftLoss = SftLossT<float>;
using SftLossD = SftLossT<double>;
class MinibatchSampler;
struct RlPreset;

// gea/eval/
class BenchmarkEvaluation;

}  // namespace gea
