<?xml version="1.0" encoding="utf-8"?>
<!-- The seed's multi-object scene: four separate block letters spelling ECCV,
     on a floor under one point light.
     A plain Mitsuba 3 scene; shadowcarve's additions are in eccv.toml. -->
<scene version="3.0.0">
    <!-- Four separate objects; nothing in shadowcarve needs to know how many. -->
    <shape type="ply" id="letter0_E">
        <string name="filename" value="meshes/eccv_0.ply"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.75, 0.72, 0.68"/>
        </bsdf>
    </shape>
    <shape type="ply" id="letter1_C">
        <string name="filename" value="meshes/eccv_1.ply"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.75, 0.72, 0.68"/>
        </bsdf>
    </shape>
    <shape type="ply" id="letter2_C">
        <string name="filename" value="meshes/eccv_2.ply"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.75, 0.72, 0.68"/>
        </bsdf>
    </shape>
    <shape type="ply" id="letter3_V">
        <string name="filename" value="meshes/eccv_3.ply"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.75, 0.72, 0.68"/>
        </bsdf>
    </shape>
    <!-- Known receiver: a 20 x 20 floor at y = 0, normal +Y. -->
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="10"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5, 0.5, 0.5"/>
        </bsdf>
    </shape>

    <emitter type="point" id="light">
        <point name="position" x="1.5" y="3.0" z="1.0"/>
        <rgb name="intensity" value="40"/>
    </emitter>
</scene>
