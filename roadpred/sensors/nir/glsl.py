"""GLSL source of the NIR renderer's GL passes (:mod:`roadpred.sensors.nir.passes`), as Python strings.

Geometry passes share :data:`VERTEX` (pyrender's vertex transform, ``P V M inst_m p``, so depth is
bit-identical to pyrender's passes):

- :data:`LABEL`: the class code (class id + 1) of the drawn mesh (no multisampling: labels + depth);
- :data:`ATTRIBUTES`: the vertex attributes of :mod:`roadpred.sensors.nir.meshes` (multisampled);
- :data:`BARE`: a constant colour (the floor the benchmark measures against).

:data:`SHADE` runs once per pixel on a full-screen triangle (:data:`FULLSCREEN`): the headlamp
photometry of :func:`roadpred.sensors.nir.photometry.shade` at the label pass's depth along the
pixel's ray, with the world-anchored ground texture, the wet road, the water film and lying snow of
:mod:`roadpred.sensors.nir.weather` (the same formulas, in float32). The weather features present
(``WET``, ``FILM``, ``SNOW_COVER``, ``FOG``: :func:`shade_source`) are compiled in or out, because
llvmpipe runs every branch of a shader for every pixel; every material, beam, texture and
weather parameter is a uniform (set per frame from :class:`roadpred.sensors.nir.look.NirLook` and the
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

#: the low-beam pattern (:meth:`roadpred.sensors.nir.photometry.LowBeam.intensity_cd`) and its uniform
BEAM = """
// LowBeam: tan(cutoff), tan(step), tan(rise), 1/tan(edge), 1/tan(sigma_h), 1/tan(sigma_v),
// foreground fraction, 1/tan(fg sigma_v), 1/tan(fg sigma_h), above fraction, peak [cd]
uniform float beam[11];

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
uniform vec2 observation;       // (ref, 1 / width) [rad, 1/rad]
uniform float extinction;       // fog [1/m]
uniform vec2 retro_code;        // meshes.RETRO_KNEE_MCD, RETRO_LOG_SPAN (the G channel's log encoding)
uniform float lateral_per_m;    // meshes.LATERAL_CODE_PER_M
uniform vec3 normals[256];      // unit normal (ego axes) of each normal code (NirRenderer._normal_lut)
uniform vec2 cam_world;         // camera x, y (world) [m]
uniform vec2 cos_sin_heading;
// texture: 1/fine cell, 1/coarse cell, fine amplitude, coarse amplitude, 1/fade range
uniform float texture_k[5];
// wet road: wetness, paint albedo threshold, film depth [mm], rut water in rain [mm], water index,
// track drying, (1 - r_e)(1 - r_i), r_i (Lekner & Dorf), 1 / RR transmission, 1 / texture depth [1/mm]
uniform float wet[10];
// lying snow: verge start, road start, 1/soft, half lane width, snow albedo, snow retro,
// wheel track offset from the lane centre, half track width, track edge [m]
uniform float snow[9];

const float PI = 3.141592653589793;

BEAM_FUNCTIONS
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
    float retro = retro_code.x * (exp(float(byte.g) * (retro_code.y / 255.0)) - 1.0);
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
        if (on_road) {  // weather.wet_road and water_film, wheel tracks from the lateral code
            bool paint = albedo > wet[1];
            float lateral_w = (float(byte.a) - 128.0) / lateral_per_m;
            float lane_w = abs(abs(lateral_w) - snow[3]);
            float in_track = 1.0 - clamp((abs(lane_w - snow[6]) - snow[7]) / snow[8], 0.0, 1.0);
            float w = wet[0] * (1.0 - wet[5] * in_track);
            float factor = 1.0 - w * (1.0 - wet[6] / (1.0 - wet[7] * ga));
            ga *= factor;
            gr = paint ? gr : gr * factor;
#ifdef FILM
            float h = wet[2] + wet[3] * in_track;
            float x = clamp((h * wet[9] - 0.2) / 0.8, 0.0, 1.0);
            float cover = x * x * (3.0 - 2.0 * x);
            float through = water_transmission(dot(normal, p_ego) / length(p_ego));
            float t2 = through * through;
            ga *= 1.0 - cover + cover * t2;
            gr *= 1.0 - cover + cover * (paint ? min(t2 * wet[8], 1.0) : t2);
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
    return SHADE.replace("FEATURES", "".join(f"#define {n} 1\n" for n in names)).replace("BEAM_FUNCTIONS", BEAM)


#: falling snow and rain (:func:`roadpred.sensors.nir.weather.add_particles`, the same float32 steps): the
#: vertex shader moves each particle (its start offset in a static buffer) with the box, lights it and
#: projects both ends of its streak; the geometry shader emits one point per streak sample at the
#: centre of its nearest pixel where it is in front of the scene; the fragments are added to the
#: radiance (additive blending)
PARTICLE_VERTEX = """
#version 330 core
layout(location = 0) in vec3 base;  // start offset in [0, 1)^3
uniform vec3 box;                   // box size [m]
uniform vec3 offset;                // (velocity t - box centre + box / 2) mod box, world axes [m]
uniform mat3 world_to_ego;          // rotation, world axes to ego axes
uniform vec3 centre_ego;            // box centre in the ego frame [m]
uniform mat3 ego_to_cam;            // p_cam = ego_to_cam p_ego + cam_t
uniform vec3 cam_t;
uniform vec2 focal;                 // fx, fy [px]
uniform vec2 principal;             // cx, cy [px]
uniform vec2 size;                  // image width, height [px]
uniform vec3 streak_back;           // ego displacement from the streak's start to its end [m]
uniform int n_lamps;
uniform vec3 lamps[4];              // headlamps, ego frame [m]
uniform vec3 cam_ego;               // optical centre, ego frame [m]
uniform float extinction;           // fog [1/m]
uniform float coverage_k;           // diameter / 2 * fx [m px]
uniform float albedo_pi;            // albedo / pi
out vec2 p0;
out vec2 p1;
out float z0;
out float z1;
out float value;
out float keep;

BEAM_FUNCTIONS

vec3 project(vec3 c)
{
    return vec3(focal.x * c.x / c.z + principal.x, focal.y * c.y / c.z + principal.y, c.z);
}

bool inside(vec3 q)
{
    return q.z > 0.0 && q.x >= -0.5 && q.x < size.x - 0.5 && q.y >= -0.5 && q.y < size.y - 0.5;
}

void main()
{
    vec3 rel = mod(base * box + offset, box) - 0.5 * box;
    vec3 ego = centre_ego + world_to_ego * rel;
    vec3 c0 = ego_to_cam * ego + cam_t;
    vec3 c1 = c0 - ego_to_cam * streak_back;
    vec3 q0 = project(c0);
    vec3 q1 = project(c1);
    keep = (c0.z > 0.3 && c1.z > 0.3 && (inside(q0) || inside(q1))) ? 1.0 : 0.0;
    p0 = q0.xy;
    p1 = q1.xy;
    z0 = c0.z;
    z1 = c1.z;
    gl_Position = vec4(0.0, 0.0, 0.0, 1.0);
    value = 0.0;
    if (keep < 0.5) {  // out of view: no light to compute
        return;
    }
    float cam_dist = length(ego - cam_ego);
    float light = 0.0;
    for (int i = 0; i < n_lamps; ++i) {
        vec3 r = ego - lamps[i];
        float intensity = 0.0;
        if (r.x > 0.05) {
            float inv_x = 1.0 / r.x;
            intensity = intensity_cd(r.y * inv_x, r.z * inv_x);
        }
        float r2 = max(dot(r, r), 1e-4);
        light += intensity / r2 * exp(-extinction * (sqrt(r2) + cam_dist));
    }
    float k = coverage_k / c0.z;
    value = light * albedo_pi * min(PI * k * k, 1.0);
}
"""

PARTICLE_GEOMETRY = """
#version 330 core
layout(points) in;
layout(points, max_vertices = STREAK_SAMPLES) out;
in vec2 p0[];
in vec2 p1[];
in float z0[];
in float z1[];
in float value[];
in float keep[];
out float sample_index;              // captured by transform feedback: row * width + column
out float sample_value;             // [cd m^-2]
uniform sampler2D depth_tex;        // label pass depth buffer (window z)
uniform vec2 clip;                  // znear, zfar [m]
uniform vec2 size;                  // image width, height [px]
uniform int streaked;               // 1: rain streaks (samples along p0..p1), 0: one point

void emit(vec2 p, float z, float v)
{
    if (!(z > 0.3 && p.x > -0.5 && p.x < size.x - 0.5 && p.y > -0.5 && p.y < size.y - 0.5)) {
        return;
    }
    ivec2 px = ivec2(roundEven(p));
    float w = texelFetch(depth_tex, ivec2(px.x, int(size.y) - 1 - px.y), 0).r;
    if (w < 1.0) {  // a surface: the particle shows only in front of it
        float behind = (2.0 * clip.x * clip.y) / (clip.y + clip.x - (2.0 * w - 1.0) * (clip.y - clip.x));
        if (!(z < behind)) {
            return;
        }
    }
    gl_Position = vec4(0.0, 0.0, 0.0, 1.0);  // not rasterized
    sample_index = float(px.y * int(size.x) + px.x);
    sample_value = v;
    EmitVertex();  // points: each vertex is a primitive of its own
}

void main()
{
    if (keep[0] < 0.5) {
        return;
    }
    if (streaked == 0) {
        emit(p0[0], z0[0], value[0]);
        return;
    }
    int n = int(clamp(ceil(length(p1[0] - p0[0])), 1.0, float(STREAK_SAMPLES)));
    float denom = float(max(n - 1, 1));
    for (int i = 0; i < n; ++i) {
        float a = float(i) / denom;
        emit(p0[0] + a * (p1[0] - p0[0]), z0[0] + a * (z1[0] - z0[0]), value[0] / float(n));
    }
}
"""

PARTICLE_FRAGMENT = """
#version 330 core
layout(location = 0) out float radiance;
void main()
{
    radiance = 0.0;  // never run: the rasterizer is off while the samples are captured
}
"""
#: the particle pass's outputs captured by transform feedback, in buffer order
PARTICLE_CAPTURE = ("sample_index", "sample_value")


def particle_sources(streak_samples: int) -> tuple[str, str, str]:
    """(vertex, geometry, fragment) GLSL of the particle pass with at most ``streak_samples`` per streak."""
    vertex = PARTICLE_VERTEX.replace("BEAM_FUNCTIONS", "const float PI = 3.141592653589793;\n" + BEAM)
    return vertex, PARTICLE_GEOMETRY.replace("STREAK_SAMPLES", str(int(streak_samples))), PARTICLE_FRAGMENT


#: the fog's backscatter veil (:func:`roadpred.sensors.nir.weather.fog_veil`, the same float32 steps) on the
#: coarse grid of pixels ``(step / 2 + step * i, step / 2 + step * j)``, one fragment per grid point
FOG_VEIL = """
#version 330 core
layout(location = 0) out float veil;
uniform sampler2D depth_tex;        // label pass depth buffer (window z)
uniform vec3 ray_u;                 // ray_ego = ray_0 + column * ray_u + row * ray_v (rows top down)
uniform vec3 ray_v;
uniform vec3 ray_0;
uniform float rows;                 // image height [px]
uniform vec2 clip;                  // znear, zfar [m]
uniform int n_lamps;
uniform vec3 lamps[4];              // lamp minus camera, ego axes [m]
uniform float extinction;           // fog [1/m]
uniform int grid_step;              // pixels between grid points
uniform float grid_rows;            // rows of the grid
uniform float veil_k[4];            // samples, nearest sample [m], range where nothing is hit [m], backscatter [1/sr]

BEAM_FUNCTIONS

void main()
{
    int column = grid_step / 2 + grid_step * int(gl_FragCoord.x);
    int row = grid_step / 2 + grid_step * (int(grid_rows) - 1 - int(gl_FragCoord.y));
    float w = texelFetch(depth_tex, ivec2(column, int(rows) - 1 - row), 0).r;
    float depth = w == 1.0 ? 0.0
        : (2.0 * clip.x * clip.y) / (clip.y + clip.x - (2.0 * w - 1.0) * (clip.y - clip.x));
    vec3 ray = ray_0 + float(column) * ray_u + float(row) * ray_v;
    float ray_len = sqrt(dot(ray, ray));
    float far = depth > 0.0 ? depth : veil_k[2] / ray_len;
    float near = veil_k[1];
    float ratio = max(far / near, 1.0001);
    float log_ratio = log(ratio);
    int n = int(veil_k[0]);
    float sum = 0.0;
    for (int k = 0; k < n; ++k) {
        float z = near * pow(ratio, (float(k) + 0.5) / float(n));
        vec3 p = z * ray;
        float s = z * ray_len;
        float v = 0.0;
        for (int i = 0; i < n_lamps; ++i) {
            vec3 d = p - lamps[i];
            float r2 = max(dot(d, d), 0.01);
            float intensity = 0.0;
            if (d.x > 0.05) {
                float inv_x = 1.0 / d.x;
                intensity = intensity_cd(d.y * inv_x, d.z * inv_x);
            }
            v += intensity / r2 * exp(-extinction * (sqrt(r2) + s));
        }
        sum += v * (z * log_ratio / float(n)) * ray_len;
    }
    veil = extinction * veil_k[3] * sum;
}
"""


def fog_veil_source() -> str:
    """:data:`FOG_VEIL` with the beam pattern filled in."""
    return FOG_VEIL.replace("BEAM_FUNCTIONS", BEAM)
