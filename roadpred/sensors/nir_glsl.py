"""GLSL source of the NIR renderer's GL passes (:mod:`roadpred.sensors.nir_gl`), as Python strings.

Geometry passes share :data:`VERTEX` (pyrender's vertex transform, ``P V M inst_m p``, so depth is
bit-identical to pyrender's passes):

- :data:`LABEL`: the class code (class id + 1) of the drawn mesh (no multisampling: labels + depth);
- :data:`ATTRIBUTES`: the vertex attributes of :mod:`roadpred.sensors.meshes` (multisampled);
- :data:`BARE`: a constant colour (the floor the benchmark measures against).

:data:`SHADE` runs once per pixel on a full-screen triangle (:data:`FULLSCREEN`): the headlamp
photometry of :func:`roadpred.sensors.nir_photometry.shade` at the label pass's depth along the
pixel's ray, with the world-anchored ground texture, the wet road, the water film and lying snow of
:mod:`roadpred.sensors.nir_weather` (the same formulas, in float32). The weather features present
(``WET``, ``FILM``, ``SNOW_COVER``, ``FOG``: :func:`shade_source`) are compiled in or out, because
llvmpipe runs every branch of a shader for every pixel; every material, beam, texture and
weather parameter is a uniform (set per frame from :class:`roadpred.sensors.nir.NirLook` and the
weather), none is a constant of the GLSL text, so changing a material needs no new shader.
"""

from __future__ import annotations

VERTEX = """
#version 330 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec4 color_0;
layout(location = 2) in mat4 inst_m;  // a constant identity, as pyrender's non-instanced meshes
uniform mat4 P;
uniform mat4 V;
uniform mat4 M;
out vec4 attrib;
void main()
{
    gl_Position = P * V * M * inst_m * vec4(position, 1);
    attrib = color_0;
}
"""

LABEL = """
#version 330 core
uniform vec3 color;
out vec4 frag_color;
void main()
{
    frag_color = vec4(color, 1.0);
}
"""

ATTRIBUTES = """
#version 330 core
in vec4 attrib;
out vec4 frag_color;
void main()
{
    frag_color = clamp(attrib, 0.0, 1.0);
}
"""

BARE = """
#version 330 core
out vec4 frag_color;
void main()
{
    frag_color = vec4(1.0, 0.0, 0.0, 1.0);
}
"""

FULLSCREEN = """
#version 330 core
void main()
{
    vec2 corner = vec2(float((gl_VertexID & 1) << 2), float((gl_VertexID & 2) << 1));
    gl_Position = vec4(corner - 1.0, 0.0, 1.0);
}
"""

SHADE = """
#version 330 core
FEATURES
layout(location = 0) out float radiance;

uniform sampler2D depth_tex;    // label pass depth buffer (window z)
uniform sampler2D label_tex;    // label pass class code
uniform sampler2D attrib_tex;   // resolved attribute pass (meshes.encode_attributes)
uniform vec3 ray_u;             // ray_ego = ray_0 + column * ray_u + row * ray_v (rows top down)
uniform vec3 ray_v;
uniform vec3 ray_0;
uniform float rows;             // image height [px]
uniform sampler2D tex_fine;
uniform sampler2D tex_coarse;
uniform sampler2D tex_snow;
uniform vec2 clip;              // znear, zfar [m]
uniform float road_code;        // class code of the road (class id + 1) / 255
uniform int n_lamps;
uniform vec3 lamps[4];          // lamp minus camera, ego axes [m]
// LowBeam: tan(cutoff), tan(step), tan(rise), 1/tan(edge), 1/tan(sigma_h), 1/tan(sigma_v),
// foreground fraction, 1/tan(fg sigma_v), 1/tan(fg sigma_h), above fraction, peak [cd]
uniform float beam[11];
uniform vec2 observation;       // (ref, 1 / width) [rad, 1/rad]
uniform float extinction;       // fog [1/m]
uniform float retro_max;        // meshes.RETRO_MAX_MCD
uniform float lateral_per_m;    // meshes.LATERAL_CODE_PER_M
uniform vec3 normals[256];      // unit normal (ego axes) of each normal code (NirRenderer._normal_lut)
uniform vec2 cam_world;         // camera x, y (world) [m]
uniform vec2 cos_sin_heading;
// texture: 1/fine cell, 1/coarse cell, fine amplitude, coarse amplitude, 1/fade range
uniform float texture_k[5];
// wet road: wetness, paint threshold [mcd], film cover, submerged bead loss, water index
uniform float wet[5];
// lying snow: verge start, road start, 1/soft, half lane width, snow albedo, snow retro,
// wheel track offset from the lane centre, half track width, track edge [m]
uniform float snow[9];

const float PI = 3.141592653589793;

float intensity_cd(float tan_h, float tan_v)
{
    float cutoff = beam[0] + clamp(-tan_h * beam[1], 0.0, beam[2]);
    float below = tan_v - cutoff;
    float edge = clamp(0.5 - below * beam[3], 0.0, 1.0);
    float a = tan_h * beam[4];
    float b = below * beam[5];
    float horizontal = exp(-(a * a));
    float core = exp(-(b * b));
    float c = below * beam[7];
    float d = tan_h * beam[8];
    float broad = beam[6] * exp(-(c * c) - (d * d));
    float shape = (core * horizontal + broad) * edge + beam[9] * horizontal * (1.0 - edge);
    return beam[10] * shape;
}

float water_transmission(float cos_incidence)
{
    float n = wet[4];
    float ci = clamp(abs(cos_incidence), 1e-6, 1.0);
    float st = sqrt(1.0 - ci * ci) / n;
    float ct = sqrt(max(1.0 - st * st, 0.0));
    float rs = (ci - n * ct) / (ci + n * ct);
    float rp = (ct - n * ci) / (ct + n * ci);
    return 1.0 - 0.5 * (rs * rs + rp * rp);
}

float tile(sampler2D tex, float x, float y, float k)
{
    return texelFetch(tex, ivec2(int(x * k) & 511, int(y * k) & 511), 0).r;
}

void main()
{
    ivec2 px = ivec2(gl_FragCoord.xy);
    float z = texelFetch(depth_tex, px, 0).r;
    if (z == 1.0) {  // sky: nothing hit
        radiance = 0.0;
        return;
    }
    float depth = (2.0 * clip.x * clip.y) / (clip.y + clip.x - (2.0 * z - 1.0) * (clip.y - clip.x));
    vec3 ray = ray_0 + (gl_FragCoord.x - 0.5) * ray_u + (rows - gl_FragCoord.y - 0.5) * ray_v;
    vec3 p_ego = depth * ray;
    ivec4 byte = ivec4(round(texelFetch(attrib_tex, px, 0) * 255.0));
    float albedo = float(byte.r) / 255.0;
    float g = float(byte.g) / 255.0;
    float retro = g * g * retro_max;
    vec3 normal = normals[byte.b];
    bool facing = byte.b == 255;
    if (byte.b == 0) {
        float wx = cam_world.x + cos_sin_heading.x * p_ego.x - cos_sin_heading.y * p_ego.y;
        float wy = cam_world.y + cos_sin_heading.y * p_ego.x + cos_sin_heading.x * p_ego.y;
        float fine = tile(tex_fine, wx, wy, texture_k[0]);
        float coarse = tile(tex_coarse, wx, wy, texture_k[1]);
        float r = depth * texture_k[4];
        float fade = 1.0 / (1.0 + r * r);
        float t = max(1.0 + texture_k[2] * fine * fade + texture_k[3] * coarse, 0.2);
        float ga = albedo * t;
        float gr = retro * t;
#if defined(WET) || defined(SNOW_COVER)
        bool on_road = abs(texelFetch(label_tex, px, 0).r - road_code) < 0.5 / 255.0;
#endif
#ifdef WET
        if (on_road) {
            bool paint = retro > wet[1];
            ga *= 1.0 - 0.35 * wet[0];
            gr *= 1.0 - (paint ? 0.8 : 0.6) * wet[0];
#ifdef FILM
            float through = water_transmission(dot(normal, p_ego) / length(p_ego));
            float scale = 1.0 - wet[2] + wet[2] * through * through;
            float bead = paint ? 1.0 - wet[2] * wet[3] : 1.0;
            ga *= scale;
            gr *= scale * bead;
#endif
        }
#endif
#ifdef SNOW_COVER
        {
            float field = tile(tex_snow, wx, wy, texture_k[1]);
            float verge = clamp((field - snow[0]) * snow[2], 0.0, 1.0);
            float road = clamp((field - snow[1]) * snow[2], 0.0, 1.0);
            float lateral = (float(byte.a) - 128.0) / lateral_per_m;
            float lane = abs(abs(lateral) - snow[3]);
            float track = clamp((abs(lane - snow[6]) - snow[7]) / snow[8], 0.0, 1.0);
            float cover = on_road ? road * track : verge;
            ga = ga + cover * (snow[4] - ga);
            gr = gr + cover * (snow[5] - gr);
        }
#endif
        albedo = ga;
        retro = gr;
    }
    float inv_p = inversesqrt(dot(p_ego, p_ego));
    float diffuse = albedo * (1.0 / PI);
    float retro_l = retro * 1e-3;
    float sum = 0.0;
    for (int i = 0; i < n_lamps; ++i) {
        vec3 dv = p_ego - lamps[i];
        float d2 = max(dot(dv, dv), 1e-4);
        float inv_d = inversesqrt(d2);
        float intensity = 0.0;
        if (dv.x > 0.05) {
            float inv_x = 1.0 / dv.x;
            intensity = intensity_cd(dv.y * inv_x, dv.z * inv_x);
        }
        float cos_n = facing ? 1.0 : abs(dot(dv, normal)) * inv_d;
        float cos_obs = dot(p_ego, dv) * inv_d * inv_p;
        float alpha = sqrt(max(1.0 - cos_obs * cos_obs, 0.0));
        float excess = max(alpha - observation.x, 0.0) * observation.y;
        float term = intensity * (inv_d * inv_d) * (diffuse * cos_n + retro_l / (1.0 + excess * excess));
#ifdef FOG
        term *= exp(-extinction * (1.0 / inv_d + 1.0 / inv_p));
#endif
        sum += term;
    }
    radiance = sum;
}
"""


def shade_source(wet: bool, film: bool, snow_cover: bool, fog: bool) -> str:
    """:data:`SHADE` with the weather features that are present compiled in."""
    names = [n for n, on in (("WET", wet or film), ("FILM", film), ("SNOW_COVER", snow_cover), ("FOG", fog)) if on]
    return SHADE.replace("FEATURES", "".join(f"#define {n} 1\n" for n in names))
